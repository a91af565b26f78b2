# Newton SolverMuJoCo on the mujoco-warp backend.
physics_hz: 200.0       # physics rate (5 ms steps); the safety indicators are checked at every physics step
iterations: 20
ls_iterations: 10
solver: newton          # newton or cg
integrator: implicitfast
cone: pyramidal
njmax: 160              # constraint rows per world
nconmax: 48             # contacts per world
joint_armature: 0.01    # kg m^2 per robot joint
joint_damping: 0.2      # N m s / rad
motor_speed_limit: true   # torque falls to zero at the joint top speed (DC motor line)
gravity_compensation: true
cuda_graph: true
visual_shapes: false    # keep the URDF's visual-only shapes (for a viewer); the physics and our animations never use them
