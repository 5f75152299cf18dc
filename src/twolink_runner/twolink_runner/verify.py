"""Gains run through the node graph on a given plant, measured as the simulator measures
them (``twolink tune --verify``)."""
from __future__ import annotations

import os
import tempfile

import numpy as np

from twolink_core import interfaces
from twolink_core.parameter_file import dump_parameter_file
from twolink_core.parameter_file import load_scenario
from twolink_core.parameter_file import node_key
from twolink_core.sim.metrics import series_figures
from twolink_core.sim.simulation import Scenario
from twolink_core.units import DEG_PER_RAD
from twolink_runner.session import GraphSession


def graph_run_file(data: dict, plant: Scenario, gains: dict, kind: str) -> dict:
    """A parameter file: ``data`` with the plant node on ``plant``'s robot, the controller
    on these gains (its model stays the file's), and the trajectory ``kind``."""
    out = dict(data)
    out[node_key(interfaces.PLANT_NODE)] = {'ros__parameters': {
        'robot': plant.robot.to_dict()}}
    section = dict(out.get(node_key(interfaces.CONTROLLER_NODE), {}).get(
        'ros__parameters', {}))
    section['controller'] = {**section.get('controller', {}), **gains}
    out[node_key(interfaces.CONTROLLER_NODE)] = {'ros__parameters': section}
    shared = dict(out['/**']['ros__parameters'])
    shared['trajectory'] = {**shared.get('trajectory', {}), 'kind': kind}
    out['/**'] = {'ros__parameters': shared}
    return out


def graph_metrics(data: dict, duration_s: float, domain_id: int | None = None,
                  log_dir: str | None = None, final_window_s: float = 0.5) -> dict:
    """RMSE, final error (deg) and saturation share per joint of one lockstep graph run of
    the parameter file ``data``, by the batch's definitions
    (:func:`twolink_core.sim.metrics.series_figures`)."""
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64
    with tempfile.NamedTemporaryFile('w', suffix='.yaml', delete=False) as stream:
        stream.write(dump_parameter_file(data))
        path = stream.name
    try:
        with GraphSession(params_file=path, overrides=['timing.mode:=lockstep',
                                                       f'plant.stop_after_s:={duration_s}'],
                          domain_id=domain_id, log_dir=log_dir) as session:
            states = session.record(interfaces.JOINT_STATES, JointState)
            refs = session.record(interfaces.REFERENCE, JointState)
            pwms = [session.record(t, Float64) for t in interfaces.PWM]
            session.start(timeout_s=60.0)
            session.run_until_sim_time(duration_s - 1e-3, timeout_s=60.0 + 30.0 * duration_s)
            session.settle_last_step()
    finally:
        os.unlink(path)
    n = int(round(duration_s * 1000.0))
    q = np.array([list(m.position) for m in states.messages[:n]])
    r = np.array([list(m.position) for m in refs.messages[:n]])
    m = min(len(pwms[0]), len(pwms[1]))
    pwm = np.column_stack([[msg.data for msg in rec.messages[:m]] for rec in pwms])
    limit = load_scenario(data).robot.driver.pwm_max_counts
    fig = series_figures(r[:len(q)], q[:len(r)], pwm, limit, int(final_window_s * 1000))
    return {'rmse_deg': fig['rmse'] * DEG_PER_RAD,
            'final_error_deg': fig['final_error'] * DEG_PER_RAD,
            'saturation_fraction': fig['saturation_fraction'], 'samples': int(len(q))}
