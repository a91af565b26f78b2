# safe-skills rollout: the env under the untrained policy's action noise; prints violation rates, safety rate, steps/s.
defaults:
  - env: ambidex_box
  - sim: default
  - safety: default
  - _self_
  - override hydra/job_logging: none  # safe-skills writes cli.log itself (what the console showed)

device: auto          # auto (cuda when a GPU is visible, else cpu), cpu, cuda or cuda:N
seed: 0
threads: auto         # torch's CPU threads: auto = 1 per process on the CPU device (torch's default on CUDA; an
                      # OMP_NUM_THREADS in the environment is kept), or a number

rollout:
  steps: 300          # policy steps (25 Hz by default: 4 episodes of T = 75 per world)
  noise: beta         # beta: the untrained skill policy's own noise (std below, mean 0 = home); gaussian; uniform; zero
  std: 0.25           # std of beta / gaussian noise (the skill policy's policy.init_std)
  action_scale: 1.0   # uniform: actions in [-action_scale, action_scale]^14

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
