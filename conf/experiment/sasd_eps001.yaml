# @package _global_
# SASD with epsilon = 0.01
defaults:
  - sasd
algo:
  epsilon: 0.01
