"""Names shared by every node, the recorder, the analysis and the tests (one source).

Topic names are relative, so ``-r __ns:=/other`` moves the whole graph; the default
namespace is :data:`DEFAULT_NAMESPACE`. ``/clock`` is absolute by ROS convention.
"""
JOINT_NAMES = ('joint1', 'joint2')
DEFAULT_NAMESPACE = '/twolink'

#: sensor_msgs/JointState, trajectory -> controller: desired position [rad], velocity
#: [rad/s] and acceleration [rad/s^2] (carried in the effort field).
REFERENCE = 'reference'
#: trajectory_msgs/JointTrajectory input of the trajectory generator (points to follow)
JOINT_TRAJECTORY = 'joint_trajectory'
#: geometry_msgs/PointStamped input of the trajectory generator: a tip target in the
#: URDF's base_link frame (x-y plane), reached along a straight line
#: (:mod:`twolink_core.control.tip_path`)
TIP_TARGET = 'tip_target'
#: nav_msgs/Path input of the trajectory generator: tip waypoints in base_link, straight
#: lines between them (each pose's stamp the graph time it is reached at, or all 0)
TIP_PATH = 'tip_path'
#: geometry_msgs/WrenchStamped input of the (simulated) plant: a wrench at the tip in
#: base_link (force x, y and torque z; the rest is carried by the bearings), in force from
#: its stamp (graph time; 0: now) until the next one (:mod:`twolink_core.model.tip_load`)
TIP_WRENCH = 'tip_wrench'
#: geometry_msgs/WrenchStamped, plant -> recorder, your tools, latched: the wrench at the
#: tip in force, published when it changes, stamped with the step it takes effect at
PLANT_TIP_WRENCH = 'plant/tip_wrench'
#: sensor_msgs/JointState, controller -> you, recorder, with controller.observer_gain_per_s
#: > 0: the momentum observer's external joint torques (effort) [N m] at the sample it is
#: at (half its velocity window back; position and velocity of that sample)
EXTERNAL_TORQUE_ESTIMATE = 'external_torque_estimate'
#: geometry_msgs/WrenchStamped, the same: the tip force J^-T tau_ext in base_link (none
#: sent where the arm is straight or folded)
TIP_WRENCH_ESTIMATE = 'tip_wrench_estimate'
#: sensor_msgs/JointState, controller -> you, recorder, in ``controller.mode`` admittance:
#: at each control sample the admitted reference the PID follows (position, velocity: the
#: nominal reference's tip plus the virtual system's offset, through the inverse
#: kinematics) and, as effort, the external joint torques the virtual system took [N m]
#: (the estimate through its standstill rule)
ADMITTANCE_REFERENCE = 'admittance/reference'
#: geometry_msgs/WrenchStamped, the same: the tip force the virtual system took (past its
#: threshold and clip), in base_link
ADMITTANCE_WRENCH = 'admittance/wrench'
#: sensor_msgs/JointState, plant -> bridge, trajectory (its stamps are the graph's time),
#: recorder: true position, velocity, and effort = motor output torque at the joint [N*m].
JOINT_STATES = 'joint_states'
#: sensor_msgs/JointState, bridge -> controller: encoder-quantised position [rad] and
#: windowed velocity estimate [rad/s].
ENCODER_STATES = 'encoder/joint_states'
#: std_msgs/Float64 per joint, controller -> bridge: PWM command [counts], sign = direction.
PWM = tuple(f'{j}/pwm' for j in JOINT_NAMES)
#: std_msgs/Float64 per joint, bridge -> plant: motor terminal voltage [V].
VOLTAGE = tuple(f'{j}/voltage' for j in JOINT_NAMES)
#: rosgraph_msgs/Clock, plant -> ROS tools (use_sim_time), recorder: simulated time. Absolute,
#: so shared by every graph of a domain: the loop itself follows joint_states' stamps.
CLOCK = '/clock'
#: std_msgs/Float64MultiArray, controller -> recorder: the command's parts, volts, rows in
#: :data:`CONTROLLER_TERM_NAMES` order, one column per joint (layout dims term x joint).
CONTROLLER_TERMS = 'controller/terms'
CONTROLLER_TERM_NAMES = ('error', 'p', 'i', 'd', 'friction', 'feedforward', 'voltage')
#: std_msgs/Float64MultiArray, latched, controller -> bridge with controller.location
#: device: the control law's CONFIG rows for the device
#: (:func:`twolink_core.device.loop_setup.pack_law`).
DEVICE_CONFIG = 'controller/device_config'
#: std_msgs/Float64MultiArray, bridge -> controller with controller.location device: what
#: the device reports at every control tick (:func:`twolink_core.device.loop_setup.pack_terms`);
#: with the loop on the host and ``driver.report_applied``, the voltage the device applied
#: at each tick (:func:`twolink_core.device.loop_setup.pack_applied`).
DEVICE_TERMS = 'device/terms'

#: rosgraph_msgs/Clock, recorder -> plant: the newest joint_states stamp the recorder has
#: written. A lockstep plant never runs more than ``timing.max_recorder_lag_steps`` ahead
#: of a recorder that publishes it, so the bag loses nothing.
RECORDER_PROGRESS = 'recorder/progress'
#: rosgraph_msgs/Clock, plant -> runner, latched: the simulated time at which the plant
#: went idle at ``plant.stop_after_s``, published once the commands answering that last
#: step have arrived (lockstep), so a runner knows the run's last messages are out.
PLANT_IDLE = 'plant/idle'
#: rosgraph_msgs/Clock, plant -> runner and your tools: the graph's time at every
#: :data:`PLANT_PROGRESS_EVERY_STEPS`-th step, for whoever follows a run's progress. A
#: reader of the 1 kHz ``joint_states`` in another process makes every step of a composed
#: graph a DDS write (12 % of a recorded lockstep step, measured) that this saves.
PLANT_PROGRESS = 'plant/progress'
PLANT_PROGRESS_EVERY_STEPS = 20

#: The streams the live view shows (``twolink up --foxglove``). With
#: ``timing.live_feed_hz`` set, each stream's writer also publishes the first sample of
#: each period of graph time on :func:`live_topic` (the same bytes), so the view takes a
#: few dozen messages a second out of the graph's process instead of every 1 kHz one.
LIVE_STREAMS = (JOINT_STATES, REFERENCE, *PWM, CONTROLLER_TERMS)
LIVE_PREFIX = 'live/'


def live_topic(topic: str) -> str:
    """The decimated copy of the relative ``topic`` (``live/joint_states``)."""
    return LIVE_PREFIX + topic


#: The topics of the closed loop: every one must have both ends before a lockstep plant
#: takes its first step, and the recorder records them all (with /clock and the terms).
LOOP_TOPICS = (JOINT_STATES, ENCODER_STATES, REFERENCE, *PWM, *VOLTAGE)
#: What a complete record of a run holds (relative names; /clock is absolute).
RECORDED_TOPICS = (*LOOP_TOPICS, CONTROLLER_TERMS, CLOCK)

#: Node names (also the keys of the parameter file).
PLANT_NODE = 'plant'
BRIDGE_NODE = 'driver_bridge'
CONTROLLER_NODE = 'controller'
TRAJECTORY_NODE = 'trajectory_generator'
RECORDER_NODE = 'recorder'
#: the paper's friction bench (Fig. 9): an open-loop PWM in the controller's place
BENCH_NODE = 'pwm_sweep'

#: Every node: (package, executable, ``module:Class``). Each node is its own executable
#: (``ros2 run <package> <executable>``) and a class the container can compose.
NODES = {
    BRIDGE_NODE: ('twolink_control', 'driver_bridge',
                  'twolink_control.driver_bridge_node:DriverBridgeNode'),
    CONTROLLER_NODE: ('twolink_control', 'controller',
                      'twolink_control.controller_node:ControllerNode'),
    TRAJECTORY_NODE: ('twolink_trajectory', 'trajectory_generator',
                      'twolink_trajectory.trajectory_node:TrajectoryNode'),
    PLANT_NODE: ('twolink_plant', 'plant', 'twolink_plant.plant_node:PlantNode'),
    RECORDER_NODE: ('twolink_bag', 'recorder', 'twolink_bag.recorder_node:RecorderNode'),
    BENCH_NODE: ('twolink_control', 'pwm_sweep', 'twolink_control.pwm_sweep_node:PwmSweepNode'),
}
#: The closed loop's nodes, in start order (the plant last: it owns time).
LOOP_NODES = (BRIDGE_NODE, CONTROLLER_NODE, TRAJECTORY_NODE, PLANT_NODE)
#: (package, executable, node name) of the loop, in start order.
GRAPH = tuple((NODES[name][0], NODES[name][1], name) for name in LOOP_NODES)
#: The loop's wiring: each loop topic's writer node and the loop nodes that read it (the
#: recorder and probes read them too). Discovery is pairwise: a graph that shows each
#: topic with *some* writer and reader (the recorder reads every one) can still lack the
#: controller's reader of the reference, and what is sent before it matches is lost; so a
#: loop starts only once every one of these ends is in the graph, by node name.
LOOP_WIRING = {
    JOINT_STATES: (PLANT_NODE, (BRIDGE_NODE, TRAJECTORY_NODE)),
    ENCODER_STATES: (BRIDGE_NODE, (CONTROLLER_NODE,)),
    REFERENCE: (TRAJECTORY_NODE, (CONTROLLER_NODE,)),
    **{topic: (CONTROLLER_NODE, (BRIDGE_NODE,)) for topic in PWM},
    **{topic: (BRIDGE_NODE, (PLANT_NODE,)) for topic in VOLTAGE},
}
#: The executable that runs any set of nodes in one process under one executor (what a
#: component container does): ``ros2 run twolink_bringup container --nodes a,b``.
CONTAINER = ('twolink_bringup', 'container')
