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
