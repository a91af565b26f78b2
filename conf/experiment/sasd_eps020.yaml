# @package _global_
# SASD with epsilon = 0.2
algo:
  epsilon: 0.2
  safety_enabled: true
