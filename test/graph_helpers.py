"""Helpers of the topic-level tests: message arrays and the offline reference run."""
import numpy as np

from twolink_core.parameter_file import load_scenario
from twolink_core.simulation import simulate
from twolink_ros.messages import stamp_to_ns


def joint_state_arrays(messages):
    """(stamps_ns, position, velocity) arrays of recorded JointState messages."""
    stamps = np.array([stamp_to_ns(m.header.stamp) for m in messages], dtype=np.int64)
    pos = np.array([list(m.position) for m in messages])
    vel = np.array([list(m.velocity) for m in messages])
    return stamps, pos, vel


def offline(duration_s, **changes):
    """The offline simulation of the default parameter file (with scenario changes)."""
    scenario = load_scenario(duration_s=duration_s)
    return simulate(scenario.replace(**changes) if changes else scenario)


def steady_error_deg(stamps, pos, target, last_s=1.0):
    """Mean |target - position| over the last ``last_s`` seconds, per joint [deg]."""
    keep = stamps >= stamps[-1] - int(last_s * 1e9)
    return np.degrees(np.abs(np.asarray(target) - pos[keep])).mean(axis=0)


def set_parameters(session, node, values, timeout_s=30.0):
    """Call ``<node>/set_parameters`` from the probe; return the SetParametersResult list."""
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    client = session.probe.create_client(SetParameters, session.topic(f'{node}/set_parameters'))
    session.spin_until(client.service_is_ready, timeout_s, f'{node}/set_parameters')
    request = SetParameters.Request()
    request.parameters = [Parameter(name, value=value).to_parameter_msg()
                          for name, value in values.items()]
    future = client.call_async(request)
    session.spin_until(future.done, timeout_s, f'{node}/set_parameters reply')
    session.probe.destroy_client(client)
    return future.result().results


def get_parameters(session, node, names, timeout_s=30.0):
    """Call ``<node>/get_parameters``; return plain values."""
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python
    client = session.probe.create_client(GetParameters, session.topic(f'{node}/get_parameters'))
    session.spin_until(client.service_is_ready, timeout_s, f'{node}/get_parameters')
    future = client.call_async(GetParameters.Request(names=list(names)))
    session.spin_until(future.done, timeout_s, f'{node}/get_parameters reply')
    session.probe.destroy_client(client)
    return [parameter_value_to_python(v) for v in future.result().values]
