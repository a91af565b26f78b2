# SafeRL baseline: a flat task policy from scratch, with SASD's safety critic and multiplier on the task reward
# (the paper's "joint learning of the task policy and safety critic"). Needs no skills.
name: saferl
num_steps_per_env: 24   # control steps per iteration and world
epsilon: 0.05
reward_scale: 1.0       # the per-step task reward is multiplied by this
policy:                 # as the skill policy: 4 x 256
  hidden_dims: [256, 256, 256, 256]
  activation: elu
  init_std: 0.5
value:
  hidden_dims: [512, 512, 512, 512]
  activation: elu
action_bound_coef: 1.0  # penalty on the policy mean beyond the action bound [-1, 1]: coef * E[sum_i max(|mu_i| - 1, 0)^2]
ppo:
  num_learning_epochs: 5
  num_mini_batches: 4
  clip_param: 0.2
  desired_kl: 0.05
  schedule: adaptive
  gamma: 0.99
  lam: 0.95
  value_loss_coef: 1.0
  entropy_coef: 0.0
  learning_rate: 0.0003
  max_grad_norm: 1.0
safety_critic:
  hidden_dims: [512, 512, 512, 512]
  gamma: 0.99
  learning_rate: 0.0003
  num_epochs: 2
  num_mini_batches: 4
  target_tau: 0.02
  actor_term: logit     # what the actor minimises: logit (pre-tanh u, Q = tanh u; no vanishing gradient at Q -> 1) or q (Eq. 10 literally)
lagrange:
  init: 0.0
  lr: 0.05
  pid: false
  kp: 0.5
  ki: 0.05
  kd: 0.0
