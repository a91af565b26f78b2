# SASD: PPO with a skill-discovery add-on and a safety add-on (Eq. 10). Every key's meaning and check:
# src/safe_skills/algorithms/settings.py (tests/test_settings.py keeps the two in step).
name: sasd
epsilon: 0.05           # bound on the probability of failure, in (0, 1)
skill_discovery: true   # the skill-discovery add-on (false: PPO on the env's own reward, as the SafeRL baseline)
safety_enabled: true    # false: the SD baseline (the critic is only monitored, lambda stays 0)
action_bound_coef: 1.0  # gaussian policy only: penalty on the policy mean beyond the action bound [-1, 1]: coef * E[sum_i max(|mu_i| - 1, 0)^2]
ppo:
  num_learning_epochs: 5
  num_mini_batches: 4
  clip_param: 0.2       # paper IV-D
  desired_kl: 0.01      # adaptive learning rate's KL target (the paper's 0.05 let the policy run into unsafe states
                        # faster than the safety critic could learn them on the point-mass testbed; docs/sasd.md)
  schedule: adaptive
  gamma: 0.99
  lam: 0.95
  value_loss_coef: 1.0
  entropy_coef: 0.005   # keeps the skills' action noise from collapsing (point-mass coverage 109 -> 196 cells)
  learning_rate: 0.0003
  max_grad_norm: 1.0
discriminator:          # phi on the 12-value box pose, 4 x 256
  hidden_dims: [256, 256, 256, 256]
  objective: lsd        # lsd (the paper's: spectrally normalised, 1-Lipschitz phi) or metra (METRA's dual constraint)
  # multiplies phi's input, one value or one per input ([x, y, z, R00..R22] on AMBIDEX): LSD's metric. 10 cm of box
  # travel weighs as 1 (as about 0.7 rad of yaw); 1.0 is the paper's, where phi hardly sees the box's position
  # (docs/results.md, "input_scale with the present defaults"). env=pointmass sets 1.0
  input_scale: [10, 10, 10, 1, 1, 1, 1, 1, 1, 1, 1, 1]
  # > 0: phi also sees the box's heading on the table, (cos yaw, sin yaw) x this (AMBIDEX only). Weighing the
  # rotation entries instead rewards tipping the box as much as turning it (docs/results.md, 2026-12-24). 0: off
  heading_scale: 0.0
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
  lam: 0.95             # TD(lambda) of the critic's target and of the cost advantage (0: Eq. 4's one-step target)
  actor_term: advantage # the actor's safety term (docs/sasd.md): advantage (the critic's cost advantage inside PPO's
                        # surrogate, PPO-Lagrangian), q (Eq. 10 literally: lambda E[Q_safe(s, a~pi)]) or logit (its pre-tanh value)
  cost_advantage_std_floor: 0.01  # advantage: the cost advantage is divided by max(its std, this)
lagrange:
  init: 1.0             # lambda at the start: the untrained policy is safe; the constraint binds from the first update
  lr: 0.5               # projected gradient step on (E[Q_safe] - epsilon), per iteration
  normalize: true       # divide the actor's objective by 1 + lambda: lambda weighs safety against discovery, never scales both
  max_value: 100.0      # cap on lambda
  pid: false            # true: PID Lagrangian (Stooke et al. 2020) with kp, ki, kd
  constraint_on: sampled  # E[Q_safe] of the dual step over: sampled (the rollout's actions) or mean (the policy's mean action)
  normalize_entropy: true   # with normalize: PPO's entropy bonus divided by 1 + lambda too (docs/sasd.md: no collapse, larger safe repertoires)
  kp: 0.5
  ki: 0.05
  kd: 0.0
  error: absolute       # what the dual step (or PID) acts on: absolute, E[Q_safe] - epsilon, or relative,
                        # clip((E[Q_safe] - epsilon) / epsilon, -1, 1), which rises and falls at one rate (docs/sasd.md)
