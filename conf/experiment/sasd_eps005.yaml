# @package _global_
# SASD with epsilon = 0.05
algo:
  epsilon: 0.05
  safety_enabled: true
