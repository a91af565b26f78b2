# @package _global_
# SASD with epsilon = 0.1
defaults:
  - sasd
algo:
  epsilon: 0.1
