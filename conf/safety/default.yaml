# The paper's five unsafe-state indicators (section IV). I(s) = 1 when any enabled one fires.
joint_position:
  enabled: true
  fraction: 0.95        # |2 (q - mid) / (hi - lo)| > fraction
joint_velocity:
  enabled: true
  max_speed: 10.0       # rad/s
contact_force:
  enabled: true
  max_force: 100.0      # N, net contact force on any robot link
hand_speed:
  enabled: true
  max_speed: 2.0        # m/s, speed of either hand pad
workspace:
  enabled: true         # the box centre must stay inside [lower, upper] (m, world frame of its env)
  lower: [0.12, -0.45, 0.72]
  upper: [0.72, 0.45, 1.20]
modules: []             # your own constraints: modules to import (e.g. [my_pkg.box_tilt]); configure each
                        # under its name like the five above, e.g. +safety.box_tilt.max_tilt=0.4 (docs/safety.md)
