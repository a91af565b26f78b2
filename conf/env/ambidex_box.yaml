# The AMBIDEX box scene (see src/safe_skills/envs/ambidex_box_cfg.py for every field's meaning).
name: ambidex_box
num_envs: null        # null: 4096 on CUDA, 16 on the CPU
episode_length: 75    # horizon T in policy steps: 3 s at 25 Hz (the paper's 3 s, T_train = 300 at 100 Hz)
decimation: 8         # physics steps per policy step: the policy runs at sim.physics_hz / decimation = 25 Hz
urdf: null            # null: the packaged robots/ambidex_urdf/ambidex.urdf
home_pose: null       # null: safe_skills.robots.ambidex.HOME_POSE (14 values, right_j1..7 then left_j1..7)
world_spacing: 0.0
table:
  center_x: 0.42
  size_x: 0.6
  size_y: 0.9
  thickness: 0.05
  top_z: 0.70
  friction: 1.0
box:
  size: 0.2
  mass: 0.6
  friction: 1.0
  home_x: 0.42
  home_y: 0.0
reset:                  # s_0: no robot contact (the pads stay >= 1 cm clear of the box; docs/env.md)
  joint_noise: 0.02     # rad, uniform around the home pose
  box_x_noise: 0.04     # m, uniform around the box home position
  box_y_noise: 0.01     # m (towards a pad)
  box_yaw_quarter_turns: true  # yaw from {0, pi/2, pi, 3pi/2} (the cube looks the same) ...
  box_yaw_noise: 0.08   # rad ... plus this much uniform noise
action:                 # how a in [-1, 1]^14 becomes torques (src/safe_skills/envs/ambidex_box_cfg.py: ActionCfg)
  type: impedance       # impedance: a moves each joint's equilibrium (force control through a joint impedance); torque: tau = a * effort
  stiffness_hz: 1.5     # natural frequency of every joint's impedance, from its inertia at home
  damping_ratio: 1.0    # critically damped
  stiffness: null       # or 14 stiffnesses in N m / rad
  target_range: 1.0     # a = +-1 moves the equilibrium by this fraction of the joint's half-range (clipped to the range)
  target_reference: home  # from where: home (a is an absolute posture) or current (a step from the joint's present position, each control step; use a small target_range, e.g. 0.1)
  smoothing: 1.0        # alpha of a first-order filter on a (a_f += alpha (a - a_f) per control step; the law acts on a_f); 1: none
