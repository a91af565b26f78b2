# safe-skills rollout: the env with uniformly random torques; prints violation rates, safety rate, steps/s.
defaults:
  - env: ambidex_box
  - sim: default
  - safety: default
  - _self_
  - override hydra/job_logging: none  # safe-skills writes cli.log itself (what the console showed)

device: auto          # auto (cuda when a GPU is visible, else cpu), cpu, cuda or cuda:N
seed: 0

rollout:
  steps: 300          # control steps (at 100 Hz); one episode per world at the default horizon
  action_scale: 1.0   # actions are uniform in [-action_scale, action_scale]^14 (1 = full effort limits)

log:
  verbose: false      # true: Warp's messages too

hydra:
  run:
    dir: runs/rollout/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: runs/rollout-multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${sweep_subdir:${hydra:job.num},${hydra:overrides.task}}  # e.g. 0_seed-1
  job:
    chdir: false
