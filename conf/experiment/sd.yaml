# @package _global_
# SD baseline: the same skill discovery with the safety term off and lambda fixed at 0.
algo:
  safety_enabled: false
