# safe-skills train: SASD (Algorithm 1) or the SD baseline on the AMBIDEX box scene.
defaults:
  - _self_            # first: the groups below may override these defaults
  - sim: default
  - safety: default
  - algo: sasd
  - env: ambidex_box  # last: an env (e.g. env=pointmass) may set its own skill, train, network and algo sizes
  - override hydra/job_logging: none  # safe-skills writes cli.log itself (what the console showed)

device: auto          # auto (cuda when a GPU is visible, else cpu with 16 worlds), cpu, cuda, cuda:N
seed: 0
threads: auto         # torch's CPU threads: auto = 1 per process on the CPU device (torch's default on CUDA; an
                      # OMP_NUM_THREADS in the environment is kept), or a number
resume: null          # path of a checkpoint (.pt) to continue from
resume_allow_changes: false  # true: resume even where env/objective settings differ from the checkpoint's (listed)

skill:
  dim: 3              # dimension of z on the unit hypersphere
  steps_per_skill: 25   # n: a skill is held for n policy steps (1 s at 25 Hz; the paper's n_train = 100 at 100 Hz)
  min_steps_per_skill: null  # each skill held a uniform number of steps in [this, n] (null: always n, the
                             # paper's): the skills meet the faster switching a high-level policy uses (HRL: n = 5)
  continue_probability: 0.0  # a world whose episode of T steps ended safe starts its next one where it is (not from
                             # s_0) with this probability: the skills meet the states that long compositions reach
                             # (AMBIDEX only; 0: every episode from s_0, the paper's)
  max_continued: 4      # ... at most this many episodes in a row, then from s_0

train:                # the run ends at the first of max_iterations, max_env_steps and max_minutes
  max_iterations: null  # total PPO iterations (resume continues up to it); null: 1000 on CUDA, 20 on the CPU,
                        # or no limit when max_env_steps or max_minutes is set
  max_env_steps: null   # total env steps over all worlds (resume included): as many whole iterations as fit
  max_minutes: null     # wall-clock minutes of this command, set-up included (e.g. 90 or 0.5): ends with the first
                        # iteration that finishes after it, saved as at the end; resume= goes on
  num_steps_per_env: 24 # rollout length per iteration
  save_interval: 50     # write checkpoints/model_<k>.pt every this many iterations (and at the end)
  keep_checkpoints: 5   # keep the newest this many model_<k>.pt (null: all); latest.pt is always the newest

log:
  verbose: false        # true: also rsl-rl-lib's 20-line block per iteration, the model dumps and Warp's messages
  summary_every: null   # a summary line every this many iterations (null: about 10 per run)

policy:               # pi(a|s,z): 4 x 256 (paper IV-D)
  hidden_dims: [256, 256, 256, 256]
  activation: elu
  distribution: beta  # beta: bounded to [-1, 1] by construction; gaussian: N(mu, sigma), clamped by the env
  init_std: 0.25      # the initial policy's action std (state-independent, mean 0 = the home pose)
  noise_schedule:     # Beta only: both concentrations x k, k rising linearly from 1 to final_scale, then held
    final_scale: 1.0  # >= 1; 1: off; 4: about half the std at the end, the mean kept (issue 20, docs/sasd.md)
    iterations: 300   # training iterations over which k rises
value:                # value function: 4 x 512
  hidden_dims: [512, 512, 512, 512]
  activation: elu

hydra:
  run:
    dir: runs/train/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: runs/train-multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${sweep_subdir:${hydra:job.num},${hydra:overrides.task}}  # e.g. 0_epsilon-0.01
  job:
    chdir: false
