# @package _global_
# SASD (the safety term on); the epsilon experiments below only set algo.epsilon on top of it.
algo:
  safety_enabled: true
