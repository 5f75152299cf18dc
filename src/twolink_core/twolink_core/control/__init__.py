"""What decides the motor voltages: the per-joint PID (eq. 41), the friction compensator
(eq. 42), the model feedforward and the arm controller that joins them; reference
trajectories (built-in and point lists) and inverse-dynamics torque profiles; the
controller's sample handling. May import the model, the kernel and the base modules."""
