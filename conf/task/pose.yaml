# Both: reward -(position_weight ||p - p_g|| + rotation_weight theta(R, R_g)); success needs both tolerances.
name: pose
position_range: 0.15          # m
yaw_range: 3.141592653589793  # rad
yaw_reference: start         # start: yaw_range around the box's start yaw; world: around the world x axis (the box starts at a random quarter turn: the former behaviour)
position_tolerance: 0.05      # m
rotation_tolerance: 0.35      # rad
position_weight: 5.0          # per m: 0.2 m of error weighs as much as 1 rad
rotation_weight: 1.0          # per rad
episode_length: 250           # horizon T in control steps (10 s; null: env.episode_length, 75): T / n skills fit an episode
steps_per_skill: 10           # HRL: n, control steps a chosen skill is held (0.4 s; null: the skills' n_train)
reward: distance              # distance: -d(s', g) per control step (the paper's); progress: d(s, g) - d(s', g)
goal_observation: absolute    # absolute: the goal (the paper's omega(z|s,g)); relative: goal minus state; both
hold_within: null             # HRL: within this fraction of the tolerance at a skill boundary, hold the present posture for n steps instead of a skill (0: off, the paper's; null: 1.0 for HRL, 0 for SafeRL and raw-torque skills)
hold_check: step              # HRL with a hold: step (a hold may begin at the control step the goal is reached) or boundary (only at skill boundaries, the GPU runs before 2026-12-23)
max_switch_angle: 180         # HRL: degrees a skill may turn from the one in use at a switch (a farther choice is turned toward it; 180: off, the paper's)
switch_blend_steps: 0         # HRL: the first m control steps of a new skill run on skills on the way from the one in use to it (m < n; 0: off, the paper's)
