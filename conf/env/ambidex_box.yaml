# The AMBIDEX box scene (see src/safe_skills/envs/ambidex_box_cfg.py for every field's meaning).
num_envs: null        # null: 4096 on CUDA, 16 on the CPU
episode_length: 300   # horizon T in control steps
control_hz: 100.0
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
reset:
  joint_noise: 0.05     # rad, uniform around the home pose
  box_xy_noise: 0.04    # m, uniform around the box home position
  box_yaw_range: 3.141592653589793
