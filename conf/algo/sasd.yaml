# SASD: PPO on the discovery reward + lambda * E[Q_safe] (Eq. 10).
name: sasd
epsilon: 0.05           # bound on the probability of failure, in (0, 1)
safety_enabled: true    # false: the SD baseline (no safety term, lambda fixed at 0)
action_bound_coef: 1.0  # penalty on the policy mean beyond the action bound [-1, 1]: coef * E[sum_i max(|mu_i| - 1, 0)^2]
ppo:
  num_learning_epochs: 5
  num_mini_batches: 4
  clip_param: 0.2       # paper IV-D
  desired_kl: 0.05      # paper IV-D (adaptive learning rate)
  schedule: adaptive
  gamma: 0.99
  lam: 0.95
  value_loss_coef: 1.0
  entropy_coef: 0.0
  learning_rate: 0.0003
  max_grad_norm: 1.0
discriminator:          # phi on the 12-value box pose, 4 x 256
  hidden_dims: [256, 256, 256, 256]
  constraint: spectral_norm   # spectral_norm (LSD, the paper) or metra_dual (METRA)
  learning_rate: 0.0001
  num_epochs: 2
  num_mini_batches: 4
safety_critic:          # Q_safe(s, a), 4 x 512, tanh output
  hidden_dims: [512, 512, 512, 512]
  gamma: 0.99           # gamma_safe
  learning_rate: 0.0003
  num_epochs: 2
  num_mini_batches: 4
  target_tau: 0.02      # Polyak rate of the delayed target network, per gradient step
  actor_term: logit     # what the actor minimises: logit (pre-tanh u, Q = tanh u; no vanishing gradient at Q -> 1) or q (Eq. 10 literally)
lagrange:
  init: 0.0
  lr: 0.05              # projected gradient step on (E[Q_safe] - epsilon)
  pid: false            # true: PID Lagrangian (Stooke et al. 2020) with kp, ki, kd
  kp: 0.5
  ki: 0.05
  kd: 0.0
