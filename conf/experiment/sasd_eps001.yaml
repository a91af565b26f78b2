# @package _global_
# SASD with epsilon = 0.01
algo:
  epsilon: 0.01
  safety_enabled: true
