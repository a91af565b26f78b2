# SafeRL baseline: a flat task policy from scratch, with SASD's safety critic and multiplier on the task reward
# (the paper's "joint learning of the task policy and safety critic"). Needs no skills. It is SASD without
# the skill-discovery add-on: every algorithm setting comes from algo/sasd.yaml; the keys below are this
# baseline's own (its rollout length, the task reward's scale and its networks) or differ from SASD's.
defaults:
  - sasd
  - _self_

name: saferl
skill_discovery: false
num_steps_per_env: 24   # control steps per iteration and world
reward_scale: 1.0       # the per-step task reward is multiplied by this
policy:                 # as the skill policy: 4 x 256
  hidden_dims: [256, 256, 256, 256]
  activation: elu
  init_std: 0.5
value:
  hidden_dims: [512, 512, 512, 512]
  activation: elu
