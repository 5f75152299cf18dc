"""Helpers of the topic-level tests: message arrays, the offline reference run, service
calls and event predicates (a log line seen, messages counted) for ``spin_until``."""
import time

import numpy as np

from twolink_core import interfaces
from twolink_core.parameter_file import load_scenario
from twolink_core.sim.simulation import simulate
from twolink_ros.messages import stamp_to_ns


def figure(name, value):
    """A measured figure, printed (``pytest -s`` shows them; never a pass mark)."""
    print(f'FIGURE {name}={value}')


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
    """Call ``<node>/set_parameters`` from the probe; return the SetParametersResult list.
    The client is first answered once on an empty request (which changes nothing), so the
    real request, sent once, has a matched reply path."""
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    service = f'{node}/set_parameters'
    session.call(SetParameters, service, SetParameters.Request(), timeout_s)
    request = SetParameters.Request()
    request.parameters = [Parameter(name, value=value).to_parameter_msg()
                          for name, value in values.items()]
    return session.call(SetParameters, service, request, timeout_s, idempotent=False).results


def get_parameters(session, node, names, timeout_s=30.0):
    """Call ``<node>/get_parameters``; return plain values."""
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python
    reply = session.call(GetParameters, f'{node}/get_parameters',
                         GetParameters.Request(names=list(names)), timeout_s)
    return [parameter_value_to_python(v) for v in reply.values]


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
    from twolink_core.control.pid import Pid
    from twolink_core.control.pid import PidGains
    rate = terms['d'][joint] / kd if kd else 0.0
    offset = terms['friction'][joint] + terms['feedforward'][joint]
    fresh = Pid(PidGains(d=kd))
    fresh.update(terms['error'][joint], dt_s, error_dot=rate, offset=offset)
    return fresh.last.i


def log_shows(read, needle, count=1, every_s=0.02):
    """A ``spin_until`` predicate: ``needle`` appears at least ``count`` times in
    ``read()`` (a node's log). spin_until asks after every probe callback, so the log is
    read at most every ``every_s``."""
    next_read = [0.0]

    def check():
        now = time.monotonic()
        if now < next_read[0]:
            return False
        next_read[0] = now + every_s
        return read().count(needle) >= count
    return check


def wait_for_text(read, needle, timeout_s):
    """Without a session to spin (processes of another host): until ``read()`` (their
    logs or output) shows ``needle``, a line a node writes being the event; read every
    0.1 s."""
    end = time.monotonic() + timeout_s
    while needle not in read():
        assert time.monotonic() < end, f'no {needle!r} within {timeout_s:g} s:\n{read()}'
        time.sleep(0.1)


def wait_for_log(session, read, needle, timeout_s=30.0, count=1, allow_dead=False):
    """Spin until a node's log shows ``needle`` (``count`` times)."""
    session.spin_until(log_shows(read, needle, count), timeout_s,
                       f'{needle!r} in the log' + (f' {count} times' if count > 1 else ''),
                       allow_dead=allow_dead)


def wait_for_more(session, rec, n, timeout_s=30.0, allow_dead=False):
    """Spin until ``rec`` (a Recorded topic) has ``n`` more messages than now; returns the
    count it started from."""
    mark = len(rec)
    session.spin_until(lambda: len(rec) >= mark + n, timeout_s,
                       f'{n} more messages on {rec.topic}', allow_dead=allow_dead)
    return mark


def logs_of(session, name):
    """Everything the process hosting node ``name`` wrote to its log so far."""
    return ''.join(open(p.log_path).read() for p in session.graph.nodes if p.hosts(name))


def node_lines(session, name):
    """The lines node ``name`` itself logged (its logger ``<namespace>.<name>``), so a
    check reads that node's words even when it shares a process and a log file."""
    logger = f'[{session.namespace.strip("/").replace("/", ".")}.{name}]:'
    return ''.join(line for line in logs_of(session, name).splitlines(keepends=True)
                   if logger in line)


def alone(*names):
    """An arrangement with the nodes ``names`` each in a process of its own and every
    other node (the recorder too) composed in one: a test that kills a node needs that
    node alone, not five processes (each one more interpreter, DDS participant and
    serialization of every message)."""
    rest = [n for n in (*interfaces.LOOP_NODES, interfaces.RECORDER_NODE) if n not in names]
    return ','.join(['+'.join(rest), *names])
