# @package _global_
# safe-skills hrl +experiment=hrl_goal_map task=TASK skills=S.pt: the downstream set-up of the GPU runs in
# docs/results.md (2026-12-22 on): the learned goal-to-skill map proposes a skill at every high-level step and omega
# learns a small correction to it (docs/hrl.md, "HRL with the learned goal-to-skill map"). Without this preset,
# `safe-skills hrl` is the paper's: PPO from a random omega, skills held for n = 10 steps.
task:
  steps_per_skill: 5            # n: a skill is re-chosen every 5 control steps (0.2 s)
algo:
  goal_map:
    use: residual               # z = normalise(z_map + a): the map proposes, omega corrects
    std: 0.05                   # omega's starting std: the map's proposal nearly as it is (0.3 started lower)
    kl_coef: 0.1                # PPO's loss adds 0.1 x KL(omega || the map with omega's noise)
    learned:
      path_cost: closest        # a candidate skill's cost: its predicted path's least distance to the goal
      settle_within: 1.0        # ... but its time-averaged distance within 1 tolerance of the goal (stopping there)
      batch_size: 8192          # the forward model's fit at 4,096 worlds (1 M-4 M samples)
