# safe-skills hrl: a downstream task (orientation, position, pose) learned on frozen skills (algo=hrl, default)
# or by the flat SafeRL baseline (algo=saferl). The task policy of HRL has no safety term of its own.
defaults:
  - env: ambidex_box
  - sim: default
  - safety: default
  - task: orientation
  - algo: hrl
  - _self_
  - override hydra/job_logging: none  # safe-skills writes cli.log itself (what the console showed)

device: auto          # auto (cuda when a GPU is visible, else cpu with 16 worlds), cpu, cuda, cuda:N
seed: 0
threads: auto         # torch's CPU threads: auto = 1 per process on the CPU device (torch's default on CUDA; an
                      # OMP_NUM_THREADS in the environment is kept), or a number
skills: null          # checkpoint of `safe-skills train` (required for algo=hrl)
resume: null          # checkpoint of `safe-skills hrl` to continue from
resume_allow_changes: false  # true: resume even where env/task settings differ from the checkpoint's (listed)

train:                # the run ends at the first of max_iterations, max_env_steps and max_minutes
  max_iterations: null  # null: 300 on CUDA, 10 on the CPU, or no limit when max_env_steps or max_minutes is set
  max_env_steps: null   # budget in control steps over all worlds: as many whole iterations as fit in it
  max_minutes: null     # wall-clock minutes of this command, set-up included: ends with the first iteration that
                        # finishes after it, saved as at the end; resume= goes on
  save_interval: 50     # write checkpoints/model_<k>.pt every this many iterations (and at the end)
  keep_checkpoints: 5   # keep the newest this many model_<k>.pt (null: all); latest.pt is always the newest

log:
  verbose: false        # true: also rsl-rl-lib's 20-line block per iteration, the model dumps and Warp's messages
  summary_every: null   # a summary line every this many iterations (null: about 10 per run)

hydra:
  run:
    dir: runs/hrl/${task.name}-${algo.name}-${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: runs/hrl-multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${sweep_subdir:${hydra:job.num},${hydra:overrides.task}}  # e.g. 0_epsilon-0.01
  job:
    chdir: false
