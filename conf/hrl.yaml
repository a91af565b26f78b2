# safe-skills hrl: a downstream task (orientation, position, pose) learned on frozen skills (algo=hrl, default)
# or by the flat SafeRL baseline (algo=saferl). The task policy of HRL has no safety term of its own.
defaults:
  - env: ambidex_box
  - sim: default
  - safety: default
  - task: orientation
  - algo: hrl
  - _self_

device: auto          # auto (cuda when a GPU is visible, else cpu with 16 worlds), cpu, cuda, cuda:N
seed: 0
skills: null          # checkpoint of `safe-skills train` (required for algo=hrl)
resume: null          # checkpoint of `safe-skills hrl` to continue from

train:
  max_iterations: null  # null: 300 on CUDA, 10 on the CPU (unless max_env_steps is set)
  max_env_steps: null   # budget in control steps over all worlds: sets the iterations (same budget for every method)
  save_interval: 50

hydra:
  run:
    dir: runs/hrl/${task.name}-${algo.name}-${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: runs/hrl-multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra:job.num}_${hydra:job.override_dirname}
  job:
    chdir: false
