# Move the box to a target point on the table; reward -||p - p_g||, success within position_tolerance.
name: position
position_range: 0.15          # goal x, y uniform within +-this of the box's start (m)
yaw_range: 3.141592653589793  # drawn but unused by the reward
position_tolerance: 0.05      # m
rotation_tolerance: 0.35      # rad (pose task)
position_weight: 5.0          # pose task only
rotation_weight: 1.0          # pose task only
