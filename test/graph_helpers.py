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


#: after a new client sees its service, time for the server's reply writer to match the
#: client's reader too (service_is_ready says only that the request can go out; a reply
#: sent before that match is lost, which a loaded machine showed)
REPLY_MATCH_SETTLE_S = 1.0


def service_client(session, srv_type, node, service, timeout_s=30.0):
    """The probe's client of ``<node>/<service>``, made once per session and kept."""
    cache = session.__dict__.setdefault('_test_clients', {})
    name = session.topic(f'{node}/{service}')
    if name not in cache:
        client = session.probe.create_client(srv_type, name)
        session.spin_until(client.service_is_ready, timeout_s, f'{node}/{service}')
        session.spin(REPLY_MATCH_SETTLE_S)
        cache[name] = client
    return cache[name]


def set_parameters(session, node, values, timeout_s=30.0):
    """Call ``<node>/set_parameters`` from the probe; return the SetParametersResult list."""
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    client = service_client(session, SetParameters, node, 'set_parameters', timeout_s)
    request = SetParameters.Request()
    request.parameters = [Parameter(name, value=value).to_parameter_msg()
                          for name, value in values.items()]
    future = client.call_async(request)
    session.spin_until(future.done, timeout_s, f'{node}/set_parameters reply')
    return future.result().results


def get_parameters(session, node, names, timeout_s=30.0):
    """Call ``<node>/get_parameters``; return plain values."""
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python
    client = service_client(session, GetParameters, node, 'get_parameters', timeout_s)
    future = client.call_async(GetParameters.Request(names=list(names)))
    session.spin_until(future.done, timeout_s, f'{node}/get_parameters reply')
    return [parameter_value_to_python(v) for v in future.result().values]


CLEAN_START = 'first control sample from a clean state at '


def clean_starts(log):
    """Every clean controller start the log reports: (sample stamp [ns], {term: (j1, j2)})."""
    import ast
    import re
    out = []
    for line in log.split(CLEAN_START)[1:]:
        line = line.splitlines()[0]
        terms = {k: ast.literal_eval(v) for k, v in re.findall(r'(\w+)=(\([^)]*\))', line)}
        out.append((int(line.split()[0]), terms))
    return out


def integral_of_a_fresh_pid(terms, joint, kd, dt_s=1e-3):
    """The integral term a PID with a clean state computes from a logged first sample
    (its error, and the measured rate its derivative term shows): a stale integral or an
    error-difference derivative would not give the logged value."""
    from twolink_core.pid import Pid
    from twolink_core.pid import PidGains
    rate = terms['d'][joint] / kd if kd else 0.0
    offset = terms['friction'][joint] + terms['feedforward'][joint]
    fresh = Pid(PidGains(d=kd))
    fresh.update(terms['error'][joint], dt_s, error_dot=rate, offset=offset)
    return fresh.last.i
