# The point-mass testbed's task (env=pointmass): bring the point within `tolerance` of a goal inside the safe
# disk; reward built from ||p - p_g|| (src/safe_skills/tasks/point_tasks.py). The known answer: HRL on SASD's
# skills reaches the goals safely, on SD's skills it is unsafe, SafeRL from scratch is slower.
name: reach
goal_radius: 0.7              # goals uniform over the ring min_goal_radius..goal_radius (m) around the origin
min_goal_radius: 0.2          # m
tolerance: 0.15               # success: final position within this of the goal (m)
episode_length: null          # horizon T in control steps (null: env.episode_length)
steps_per_skill: 10           # HRL: n, control steps a chosen skill is held (1 s; null: the skills' n_train, 3 s)
reward: distance              # distance: -d(s', g) per control step (the paper's); progress: d(s, g) - d(s', g)
goal_observation: absolute    # absolute: the goal; relative: goal minus position; both
hold_within: null             # HRL: within this fraction of the tolerance at a skill boundary, hold the point where it is (a PD law) instead of a skill (0: off; null: 1.0 for HRL, 0 for SafeRL and raw-torque skills)
hold_check: boundary          # HRL with a hold: boundary (a hold begins at skill boundaries, what the testbed was measured with) or step (also at the control step the goal is reached)
max_switch_angle: 180         # HRL: degrees a skill may turn from the one in use at a switch (a farther choice is turned toward it; 180: off, the paper's)
switch_blend_steps: 0         # HRL: the first m control steps of a new skill run on skills on the way from the one in use to it (m < n; 0: off, the paper's)
