# Hierarchical RL on frozen skills: rsl-rl-lib's PPO for omega(z|s,g), no safety term (paper IV-C).
name: hrl
num_steps_per_env: 6    # high-level steps (skills) per iteration and world: 6 x n control steps
reward_scale: 0.01      # the high-level reward is reward_scale x the sum of the n task rewards
stochastic_skills: false  # false: the skill policy acts with its mean
policy:
  hidden_dims: [256, 256, 256]
  activation: elu
  init_std: 1.0
value:
  hidden_dims: [256, 256, 256]
  activation: elu
ppo:
  num_learning_epochs: 5
  num_mini_batches: 4
  clip_param: 0.2
  desired_kl: 0.01
  schedule: adaptive
  gamma: 0.99
  lam: 0.95
  value_loss_coef: 1.0
  entropy_coef: 0.005
  learning_rate: 0.0003
  max_grad_norm: 1.0
goal_map:               # the learned goal-to-skill map as omega's teacher or prior (docs/hrl.md); its env steps count in the budget
  use: none             # none: PPO from a random omega (the paper's); imitate: DAgger from the map, then PPO; residual: the map proposes z_map at every high-level step, omega sees it and acts z = normalise(z_map + a)
  rounds: 3             # imitate: DAgger rounds; the first acts with the map, later ones with omega's mean
  steps: null           # control steps per world recorded for the map, and per DAgger round (null: the task's T)
  epochs: 40            # imitate: passes over all labels after each round
  batch_size: 512
  learning_rate: 0.001
  std: 0.3              # omega's action std when PPO starts
  replan_every: null    # steps the map holds a skill while it practises (null: the task's n)
  value_warmup: 10      # PPO's first this many iterations fit the value function only, omega frozen
  kl_coef: 1.0          # residual: PPO's loss adds kl_coef x KL(omega || the map with omega's noise) = kl_coef |mu/sigma|^2/2, keeping the correction near the map (0: PPO as it is)
  learned:             # the map's settings, as eval.goal.learned (docs/eval.md; the same defaults)
    steps: null         # control steps recorded per world for the map, and per practice round (null: rounds' steps)
    durations: [1, 50]
    horizons: [1, 2, 4, 8, 16, 25]
    candidates: 64
    plan_depth: 2
    later_candidates: 32
    path_cost: mean       # not eval's closest + settle_within 1: as a prior that started lower and was level up to 0.39 M env steps (docs/hrl.md)
    settle_within: 0.0
    rotation_weight: 1.0  # pose: the yaw error's weight against the position error in the map's cost
    practice_rounds: 1
    hidden_dims: [256, 256]
    epochs: 60
    batch_size: 512
    learning_rate: 0.001
    validation_share: 0.1
