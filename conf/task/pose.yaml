# Both: reward -(position_weight ||p - p_g|| + rotation_weight theta(R, R_g)); success needs both tolerances.
name: pose
position_range: 0.15          # m
yaw_range: 3.141592653589793  # rad
position_tolerance: 0.05      # m
rotation_tolerance: 0.35      # rad
position_weight: 5.0          # per m: 0.2 m of error weighs as much as 1 rad
rotation_weight: 1.0          # per rad
