# safe-skills rollout: the env with uniformly random torques; prints violation rates, safety rate, steps/s.
defaults:
  - env: ambidex_box
  - sim: default
  - safety: default
  - _self_

device: auto          # auto (cuda when a GPU is visible, else cpu), cpu, cuda or cuda:N
seed: 0

rollout:
  steps: 300          # control steps (at 100 Hz); one episode per world at the default horizon
  action_scale: 1.0   # actions are uniform in [-action_scale, action_scale]^14 (1 = full effort limits)

hydra:
  run:
    dir: runs/rollout/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: runs/rollout-multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra:job.num}
  job:
    chdir: false
