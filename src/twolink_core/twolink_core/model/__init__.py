"""The arm as physics (no ROS, no control): the paper's parameters (Table 2, in SI at the
edge), kinematics, Lagrange and Newton-Euler dynamics (eq. 15-40), Stribeck friction
(eq. 42), motor and bridge, encoder, the simulated plant, and the URDF. May import the
loop's kernel and the core's base modules (config, errors, units, interfaces)."""
