# @package _global_
# The point-mass testbed (src/safe_skills/envs/pointmass/cfg.py): a known-answer env for safe skill discovery.
# A point in the plane, pushed by a bounded force against drag (top speed 0.5 m/s), must stay inside a disk of
# radius 1 m and below 0.4 m/s. SD's skills run straight at top speed, 1.5 m per skill: they leave the disk.
# `safe-skills train env=pointmass +experiment=sasd_eps005` trains on 1024 worlds on a laptop CPU in minutes.
env:
  name: pointmass
  num_envs: null        # null: 1024 on the CPU, 4096 on CUDA
  episode_length: 90    # T: 9 s, three skills of n = 30 steps
  control_dt: 0.1       # s per policy step
  substeps: 4           # integration steps per policy step; the constraints are checked after each
  force_gain: 1.0       # m/s^2 per unit action
  damping: 2.0          # 1/s: top speed force_gain / damping = 0.5 m/s
  reset_radius: 0.1     # s_0: uniform in this disk, at rest
  cuda_graph: true
  safety:
    region:
      enabled: true
      radius: 1.0       # m
    speed:
      enabled: true
      max_speed: 0.4    # m/s
skill:
  dim: 2
  steps_per_skill: 30
train:
  max_iterations: 150
  num_steps_per_env: 30
policy:
  hidden_dims: [128, 128]
value:
  hidden_dims: [128, 128]
algo:
  discriminator:
    hidden_dims: [64, 64]
    input_scale: 1.0    # the point's x, y in m: one metric already
  safety_critic:
    hidden_dims: [128, 128]
