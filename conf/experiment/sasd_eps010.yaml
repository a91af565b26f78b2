# @package _global_
# SASD with epsilon = 0.1
algo:
  epsilon: 0.1
  safety_enabled: true
