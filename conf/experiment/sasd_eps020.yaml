# @package _global_
# SASD with epsilon = 0.2
defaults:
  - sasd
algo:
  epsilon: 0.2
