# @package _global_
# SASD with epsilon = 0.05
defaults:
  - sasd
algo:
  epsilon: 0.05
