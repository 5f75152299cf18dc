"""The names of the loop's configuration choices, in the order the kernel numbers them.

:mod:`twolink_core.loop.kernel` carries a choice as its index in one of these tuples (its
``MODE_*``, ``SOURCE_*``, ``ANTIWINDUP_*`` and ``KIND_*`` constants); the config classes
(:mod:`~twolink_core.control.controller`, :mod:`~twolink_core.control.pid`,
:mod:`~twolink_core.control.trajectory`)
validate against them. Both take them from here, below every other module, so the
kernel imports no module of the core (this module imports nothing).
"""

#: controller.mode (kernel MODE_*)
MODES = ('pid', 'pid_friction', 'pid_friction_feedforward')
#: controller.mode admittance: pid_friction on a reference the estimated tip force moves
#: (twolink_core.control.admittance); the kernel computes it as pid_friction
ADMITTANCE = 'admittance'
CONTROLLER_MODES = (*MODES, ADMITTANCE)


def law_mode(mode: str) -> str:
    """The kernel's law (one of :data:`MODES`) of a controller mode."""
    return 'pid_friction' if mode == ADMITTANCE else mode
#: controller.compensator.velocity_source (kernel SOURCE_*)
VELOCITY_SOURCES = ('measured', 'desired', 'hybrid')
#: controller.location: this host's controller node, or the microcontroller
LOCATIONS = ('host', 'device')
#: controller.jointN.antiwindup_strategy (kernel ANTIWINDUP_*)
ANTI_WINDUP = ('none', 'back_calculation', 'conditional_integration')
#: trajectory.kind (kernel KIND_*)
TRAJECTORY_KINDS = ('step', 'sinusoid', 'move')
