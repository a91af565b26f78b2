# safe-skills eval: judge a trained skill repertoire (safety under other compositions and horizons,
# per-constraint statistics, diversity, zero-shot goal following, pictures). The scene, physics and safety
# settings are the ones the checkpoint was trained with; only the world count is chosen here.
defaults:
  - _self_
  - override hydra/job_logging: none  # safe-skills writes cli.log itself (what the console showed)

device: auto          # auto (cuda when a GPU is visible, else cpu), cpu, cuda or cuda:N
seed: 0
threads: auto         # torch's CPU threads: auto = 1 per process on the CPU device (torch's default on CUDA; an
                      # OMP_NUM_THREADS in the environment is kept), or a number
checkpoint: null      # a checkpoint of `safe-skills train` (.pt), or its run directory (uses checkpoints/latest.pt)
checkpoints: []       # several (e.g. SASD and SD), each a path, run directory or glob: each is evaluated, then compared
sweep: null           # a multirun directory of `safe-skills train -m`: compares the latest.pt of every job in it

env:
  num_envs: null      # parallel episodes per measurement (null: 4096 on CUDA, 16 on the CPU)

eval:
  steps_per_skill: [3, 6, 12, 25, 38, 75]  # n values (policy steps) for the safety rate at T_train (Fig. 5: the paper's 10..300 at 100 Hz)
  horizon_factor: 3   # safety over time up to horizon_factor x T_train (Fig. 6)
  stochastic: false   # false: each skill acts with the mean of pi(a|s,z); true: samples from it
  coverage:
    num_skills: null  # K random skills, each run from a reset for n_train steps (null: one per world)
    cell_size: 0.05   # metres: coverage = unique cells of this size visited by the box
  trajectories:
    num_skills: 8     # box paths drawn in box_trajectories.png
  goal:
    enabled: true
    method: learned          # how z is chosen: learned (a forward model of the skills' outcomes, below) or metra (z = normalise(phi(g) - phi(s)))
    replan_every: [1, 5]     # re-choose z every this many steps: one value or a list (null: n_train)
    kinds: [position, pose]  # goal kinds followed, each with every replan_every: position, orientation (the yaw alone) and/or pose
    horizon: null            # control steps to reach a goal (null: the longest horizon, horizon_factor x T_train; may be longer)
    position_range: 0.15     # goal x, y uniform within +-this of the box's start (m), on the table
    yaw_range: 3.141592653589793  # goal yaw uniform within +-this (rad)
    yaw_reference: start     # the yaw is drawn around the box's start yaw (start) or the world's x axis (world; the box starts at a random quarter turn)
    position_tolerance: 0.05 # success: final box position within this of the goal (m)
    rotation_tolerance: 0.35 # pose success also needs the final rotation within this of the goal (rad)
    learned:                 # method=learned: f(s, z) -> the box's x, y, yaw change after h steps of z (and the state after the last h), fitted on the skills' own outcomes
      steps: null            # control steps recorded per world (env.num_envs worlds) for the data, and per practice round (null: eval.goal.horizon)
      durations: [1, 50]     # each recorded prior skill is held for a uniform random number of steps in [low, high]
      horizons: [1, 2, 4, 8, 16, 25]  # f predicts the change after each of these many steps; a candidate is scored on its predicted distance to the goal at these horizons (path_cost)
      candidates: 64         # fresh skills from the unit sphere scored at every re-plan, besides the skill in use
      plan_depth: 2          # 1: score single skills (greedy); 2: score pairs of skills held horizons[-1] steps each, the second from the predicted state
      later_candidates: 32   # plan_depth 2: second skills scored after each first one
      path_cost: closest     # a predicted path's cost: mean (its time-averaged distance) or closest (its least distance where a skill held until the next re-plan can stop; docs/eval.md)
      settle_within: 1.0     # worlds within this many position tolerances of the goal score paths by mean whatever path_cost says (closest far, mean near; 0: off); with closest the best measured (docs/results.md)
      rotation_weight: 1.0   # pose goals: the yaw error's weight against the position error in the cost (units: position_tolerance, rotation_tolerance / rotation_weight)
      practice_rounds: 1     # then follow practice goals (other draws) with the map this many times, adding what it recorded, and fit again
      practice_replan_every: 5
      hidden_dims: [256, 256]
      epochs: 60
      batch_size: 512
      learning_rate: 0.001
      validation_share: 0.1  # share of the recorded worlds held out for the fit's report (R^2 per horizon)
  calibration:         # the safety critic's predicted failure probability against the measured one (docs/eval.md)
    enabled: true
    actions: [sampled, mean]  # sampled: the training policy, on which the critic is trained; mean: the skills as deployed
    extra_steps: null  # steps run after T_train so that later failures count (null: up to the longest horizon)
  render:
    enabled: true
    num_skills: 3     # worlds shown side by side in skills.gif
    steps: null       # control steps animated (null: 2 x n_train)
    stride: 3         # one frame every this many control steps
    fps: 20

log:
  verbose: false      # true: Warp's messages too

hydra:
  run:
    # RUN/eval/<time> for checkpoint=RUN/checkpoints/latest.pt, SWEEP/eval/<time> for sweep=SWEEP, else runs/eval/<time>
    dir: ${eval_dir:${checkpoint},${sweep},${now:%Y-%m-%d_%H-%M-%S}}
  sweep:
    dir: runs/eval-multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${sweep_subdir:${hydra:job.num},${hydra:overrides.task}}  # e.g. 0_seed-1
  job:
    chdir: false
