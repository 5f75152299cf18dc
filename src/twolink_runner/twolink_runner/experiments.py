"""The experiments of the paper, each through the real node graph with the recorder.

Every case writes ``<out>/<case>/bag`` (rosbag2, MCAP), ``<out>/<case>/analysis``
(metrics, CSV, plots, report) and node logs; each experiment writes a ``summary.json``
and the ``paper`` experiment one ``report.html`` that puts the paper's claims beside
what we measured. This module runs the graphs and the fits; the claims, their verdicts,
the plots and the report are :mod:`twolink_analysis.paper`'s.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from dataclasses import field
import json
import math
import os
import time

import numpy as np

from twolink_analysis import paper
from twolink_analysis import plots
from twolink_analysis.analysis import analyze
from twolink_analysis.friction_fit import as_table
from twolink_analysis.friction_fit import fit_eq42
from twolink_analysis.friction_fit import side_dicts
from twolink_analysis.paper import table_curve
from twolink_core import interfaces
from twolink_core.control.torque_profile import torque_profile
from twolink_core.control.trajectory import PAPER_MOVES_DEG
from twolink_core.control.trajectory import paper_move
from twolink_core.device.loop_setup import unpack_terms
from twolink_core.device.protocol import TermsFlags
from twolink_core.ident.inertia import pair_device_samples
from twolink_core.loop.codes import MODES
from twolink_core.model import dynamics as dyn
from twolink_core.model.params import PwmFrictionTable
from twolink_core.parameter_file import build_scenario
from twolink_core.timing.rates import NS_PER_S
from twolink_core.units import voltage_to_pwm
from twolink_ros.process import process_priority
from twolink_runner.processes import eprint
from twolink_runner.session import GraphSession

SETPOINT_SECONDS = 5.0
TRACKING_SECONDS = 4.0
MOVE_HOLD_SECONDS = 0.5
FRICTION_ID_SECONDS = 10.0


@dataclass
class Context:
    """Where and how an experiment runs."""

    out: str
    params: str | None = None
    domain_id: int | None = None
    set: list = field(default_factory=list)
    arrangement: str | None = None
    #: a device path / pyserial URL, or 'sim' (a virtual MCU per run); None: the plant
    hardware: str | None = None
    #: friction-id: the identification plan (None: the defaults)
    plan: object = None
    #: setpoint, tracking, admittance: simulated seconds of each run (None: the
    #: experiment's own)
    seconds: float | None = None
    started: float = field(default_factory=time.monotonic)
    #: where the cases' analyses run (:func:`run` sets it): None, in this process
    analyses: object = None

    def scenario(self):
        return build_scenario(self.params, self.set)


def _progress(case: str, total: float, started: float) -> Callable[[float], None]:
    def report(sim_s: float) -> None:
        eprint(f'  [{case}] sim {sim_s:6.2f} / {total:g} s   '
               f'(wall {time.monotonic() - started:6.1f} s)')
    return report


def run_case(ctx: Context, case: str, overrides: list[str], seconds: float,
             skip: tuple = (), driver=None, defaults: tuple = (),
             controller: str = interfaces.CONTROLLER_NODE):
    """One graph run with the recorder, then its analysis. ``defaults``: settings of the
    experiment that the user's ``--set`` may change (``overrides`` win over it);
    ``controller``: the node in the controller's place."""
    case_dir = os.path.join(ctx.out, case)
    bag = os.path.join(case_dir, 'bag')
    if os.path.exists(bag):
        import shutil
        shutil.rmtree(case_dir)
    eprint(f'[{case}] starting the graph ({", ".join(overrides) or "defaults"})')
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    overrides = overrides + [f'plant.stop_after_s:={seconds}']
    with GraphSession(params_file=ctx.params,
                      overrides=list(defaults) + list(ctx.set) + overrides,
                      domain_id=ctx.domain_id, log_dir=os.path.join(case_dir, 'logs'),
                      record_to=bag, skip_nodes=skip, controller=controller,
                      arrangement=ctx.arrangement, hardware=ctx.hardware) as session:
        # the bag is the run's record: the probe follows the recorder's progress reports
        # (every 20 steps written) and waits for the plant's plant/idle, rather than
        # taking the 1 kHz joint_states itself (a core's share the loop needs in
        # realtime); against a device, which has no plant/idle, the joint_states
        clock = interfaces.JOINT_STATES if ctx.hardware else interfaces.RECORDER_PROGRESS
        session.record(clock, JointState if ctx.hardware else Clock)
        if driver is not None:
            driver(session)
        session.start(timeout_s=90.0)
        session.run_until_sim_time(seconds, timeout_s=60.0 + 60.0 * seconds,
                                   progress=_progress(case, seconds, time.monotonic()),
                                   clock_topic=clock,
                                   idle_ends=ctx.hardware is None)
        session.settle_last_step()
    if ctx.analyses is None:
        result = analyze(bag, os.path.join(case_dir, 'analysis'), title=case)
        eprint(f'[{case}] done: {result.files["report"]}')
        return result
    return PendingAnalysis(case, ctx.analyses.submit(
        analyze, bag, os.path.join(case_dir, 'analysis'), title=case))


class PendingAnalysis:
    """A case's analysis running in the experiment's analysis process while the next
    case's graph runs (on the second core: the analysis, plots and report of a case took
    about 1 s, a fifth of its time); reading any attribute of its
    :class:`~twolink_analysis.analysis.AnalysisResult` waits for it (and raises what the
    analysis raised)."""

    def __init__(self, case: str, future) -> None:
        self._case, self._future, self._result = case, future, None

    def result(self):
        """The analysis, once it is done."""
        if self._result is None:
            self._result = self._future.result()
            eprint(f'[{self._case}] done: {self._result.files["report"]}')
        return self._result

    def __getattr__(self, name: str):
        if name.startswith('_'):
            raise AttributeError(name)
        return getattr(self.result(), name)


def analysis_process():
    """One process for the analyses of an experiment's cases (spawned: this process has
    ROS contexts and threads that a fork would copy half-way)."""
    from concurrent.futures import ProcessPoolExecutor
    import multiprocessing
    return ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context('spawn'))


def _joint_summary(result, keys) -> dict:
    return {joint: {k: m[k] for k in keys} for joint, m in result.metrics.items()}


def setpoint(ctx: Context) -> dict:
    """Fig. 14-15: the 60 degree step with the three controllers."""
    results = {m: run_case(ctx, f'setpoint_{m}', [f'controller.mode:={m}',
                                                  'trajectory.kind:=step'],
                                  ctx.seconds or SETPOINT_SECONDS)
               for m in MODES}
    plot = os.path.join(ctx.out, 'setpoint.png')
    paper.mode_plot(results, plot, '60 deg set point (Fig. 14-15)')
    keys = ('steady_state_error_deg', 'overshoot_percent', 'rise_time_s', 'settling_time_s',
            'pwm_saturated_share', 'friction_share', 'feedforward_share',
            'electrical_energy_j')
    return {'modes': {m: _joint_summary(r, keys) for m, r in results.items()}, 'plot': plot,
            'animation': paper.arm_animation(results['pid_friction'].signals,
                                             'setpoint_pid_friction')}


def tracking(ctx: Context) -> dict:
    """Fig. 16-19: the 0.5 Hz sinusoid with the three controllers."""
    results = {m: run_case(ctx, f'tracking_{m}', [f'controller.mode:={m}',
                                                  'trajectory.kind:=sinusoid'],
                           ctx.seconds or TRACKING_SECONDS) for m in MODES}
    plot = os.path.join(ctx.out, 'tracking.png')
    paper.mode_plot(results, plot, '0.5 Hz tracking (Fig. 16-19)')
    keys = ('rmse_deg', 'max_error_deg', 'pwm_saturated_share', 'friction_share',
            'feedforward_share', 'electrical_energy_j')
    return {'modes': {m: _joint_summary(r, keys) for m, r in results.items()}, 'plot': plot,
            'animation': paper.arm_animation(results['pid_friction_feedforward'].signals,
                                             'tracking_pid_friction_feedforward')}


def inverse_dynamics(ctx: Context) -> dict:
    """Fig. 6-8: required torques (Lagrange and Newton-Euler), then each move on the
    graph with model feedforward, measuring the motor torque it actually took."""
    scenario = ctx.scenario()
    robot = scenario.robot
    paper_model = dyn.ArmModel.from_params(robot.arm)              # the paper's equations
    rotor_model = dyn.ArmModel.from_params(robot.arm, robot.motor)
    out, runs = {}, {}
    for move in sorted(PAPER_MOVES_DEG):
        cfg = paper_move(move)
        prof = torque_profile(cfg, paper_model, robot.motor.stall_torque_nm)
        prof_r = torque_profile(cfg, rotor_model, robot.motor.stall_torque_nm)
        torque_plot = os.path.join(ctx.out, f'inverse_dynamics_{move}.png')
        plots.torque_profiles(prof, prof_r, robot.motor.stall_torque_nm, torque_plot,
                              f'{move}: required joint torques (Fig. '
                              f'{move.removeprefix("fig")})')
        q0 = cfg.joint1.initial_rad, cfg.joint2.initial_rad
        overrides = ['controller.mode:=pid_friction_feedforward', 'trajectory.kind:=move',
                     f'trajectory.duration_s:={cfg.duration_s}',
                     f'trajectory.joint1.initial_rad:={q0[0]}',
                     f'trajectory.joint1.target_rad:={cfg.joint1.target_rad}',
                     f'trajectory.joint2.initial_rad:={q0[1]}',
                     f'trajectory.joint2.target_rad:={cfg.joint2.target_rad}',
                     f'plant.initial_position_rad:=[{q0[0]}, {q0[1]}]']
        runs[move] = (cfg, prof, prof_r, torque_plot, run_case(
            ctx, f'move_{move}', overrides, cfg.duration_s + MOVE_HOLD_SECONDS))
    for move, (cfg, prof, prof_r, torque_plot, res) in runs.items():
        measured = np.nanmax(np.abs(res.signals.effort), axis=0)
        out[move] = {
            'move_deg': PAPER_MOVES_DEG[move], 'duration_s': cfg.duration_s,
            'initial_torque_nm': prof.initial_torque.tolist(),
            'peak_torque_nm': prof.peak_abs_torque.tolist(),
            'peak_torque_with_rotor_nm': prof_r.peak_abs_torque.tolist(),
            'lagrange_newton_euler_gap_nm': prof.formulation_gap,
            'motor_limit_nm': robot.motor.stall_torque_nm,
            'graph_peak_motor_torque_nm': measured.tolist(),
            'graph_rmse_deg': [res.metrics[j]['rmse_deg'] for j in interfaces.JOINT_NAMES],
            'graph_pwm_saturated_share': [res.metrics[j]['pwm_saturated_share']
                                          for j in interfaces.JOINT_NAMES],
            'plot': res.files['tracking_plot'], 'torque_plot': torque_plot}
    return out


def _applied_pwm(bag, time_s, driver):
    """Joint 1's PWM [counts] the device reports it applied at each sample of ``time_s``
    (``device/terms``, stamped like the samples; NaN where none came)."""
    terms = bag.find(interfaces.DEVICE_TERMS)
    applied = {stamp: voltage_to_pwm(volts[0], driver.supply_voltage_v, driver.pwm_max_counts)
               for stamp, _, volts in
               _applied_volts([] if terms is None else terms.fields['data'])}
    return np.array([applied.get(int(round(x * NS_PER_S)), math.nan) for x in time_s])


def friction_bench(ctx: Context) -> dict:
    """Section 4.1: drive joint 1 with a sinusoidal PWM on the bench (gravity off, as the
    single-motor rig of Fig. 9), record PWM and encoder velocity, fit eq. (42). The PWM
    comes from the ``pwm_sweep`` node in the controller's place (composed with the graph
    by default); from this process, a round trip per 1 ms step, the 10 s sweep took about
    5.5-9 s of wall time. Against a device the fit takes the PWM the device reports it
    applied at each sample (``driver.report_applied``): a realtime bag's PWM messages
    carry no stamp, and placed by the recorder's receive times they lagged the samples
    by up to 0.5 s (through the virtual MCU one side's Fc came out 118 % off, the other's
    -100 %, or negative and refused)."""
    scenario = ctx.scenario()
    device = ['driver.report_applied:=true'] if ctx.hardware is not None else []
    res = run_case(ctx, 'friction_id', ['robot.arm.gravity_m_s2:=0.0', *device],
                   FRICTION_ID_SECONDS, controller=interfaces.BENCH_NODE)
    sig = res.signals
    t, pwm = sig.time, sig.pwm[:, 0]
    if device:
        pwm = _applied_pwm(res.bag, t, scenario.robot.driver)
    v = np.degrees(sig.encoder_velocity[:, 0])
    counts = np.round(sig.encoder_position[:, 0] / scenario.robot.encoder.rad_per_count)
    ok = np.isfinite(pwm) & np.isfinite(v) & np.isfinite(counts)
    fit = fit_eq42(t[ok], pwm[ok], v[ok], counts[ok])
    fitted = as_table(fit)
    robot = scenario.robot
    truth = PwmFrictionTable.from_torque(robot.friction.joint1, robot.motor, robot.driver)
    table2 = PwmFrictionTable()
    rows = {}
    for name, value in fitted.items():
        true_value = getattr(truth, name)
        rows[name] = {'fitted': value, 'plant': true_value, 'table2': getattr(table2, name),
                      'error_percent': (100.0 * (value - true_value) / true_value
                                        if true_value and math.isfinite(value) else None),
                      'identifiable': math.isfinite(value)}
    plot = os.path.join(ctx.out, 'friction_id.png')
    safe = {k: (v if math.isfinite(v) else truth.to_dict()[k]) for k, v in fitted.items()}
    problems = []
    nm_per_count = (robot.driver.supply_voltage_v / robot.driver.pwm_max_counts
                    * robot.motor.torque_per_volt)
    for side in ('pos', 'neg'):
        fs, fc = safe[f'fs_{side}'], safe[f'fc_{side}']
        if fs < fc:
            # a dip flatter than the sweep resolves: breakaway and sliding fit are two
            # estimates, and the breakaway's came out lower; the curve takes Fs = Fc
            problems.append(
                f'joint 1 {side}: the breakaway (Fs = {fs * nm_per_count:.4g} N m, {fs:.1f} '
                f'counts) came out below the sliding fit\'s Coulomb friction (Fc = '
                f'{fc * nm_per_count:.4g} N m, {fc:.1f} counts): the Stribeck dip is flatter '
                'than this open-loop sweep resolves; the curve takes Fs = Fc (twolink '
                'experiment friction-id identifies it in closed loop)')
            safe[f'fs_{side}'] = fc
    plots.friction_curve(v[ok], pwm[ok], table_curve(PwmFrictionTable(**safe)),
                         table_curve(truth), table_curve(table2), plot)
    for problem in problems:
        eprint(f'[friction_id] {problem}')
    return {'parameters': rows, 'fit': side_dicts(fit), 'plot': plot, 'problems': problems,
            'note': 'vs is not identifiable from an open-loop PWM sweep: the Stribeck branch '
                    'has a negative slope (unstable) and lies below the encoder velocity '
                    'resolution (5.5 deg/s over 10 ms).'}


def _program_driver(program, record: dict):
    """The identification program in the controller's place: it answers every encoder
    sample with a PWM per joint (lockstep waits for it), and keeps what it saw. In
    realtime (a device) it reads the newest sample only, as the realtime controller does
    (:func:`twolink_ros.qos.loop_input`): a backlog answered sample by sample put commands
    computed from states up to a second old on the arm (measured against the virtual MCU:
    half the samples unanswered, the excitation tracked for 7.7 s, then the arm swung
    through full turns)."""
    def attach(session: GraphSession) -> None:
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64

        from twolink_core.model.motor import pwm_to_voltage
        from twolink_ros.messages import JOINT_STATE_CODEC
        from twolink_ros.qos import loop_input
        pubs = [session.publisher(t, Float64) for t in interfaces.PWM]
        session.record(interfaces.REFERENCE, JointState)            # the plant wants a reader
        drv = program.robot.driver
        msg = Float64()
        faults = _device_faults(session, program) if session.hardware is not None else None

        def on_encoder(raw: bytes) -> None:
            data = JOINT_STATE_CODEC.decode(raw)
            t = data.stamp_ns / NS_PER_S
            q, qd = tuple(data.position[:2]), tuple(data.velocity[:2])
            if faults is not None:
                faults(t)
            pwm = program.command(t, q, qd)
            for j in (0, 1):
                msg.data = float(pwm[j])
                pubs[j].publish(msg)
            record['time'].append(t)
            record['position'].append(q)
            record['voltage'].append((pwm_to_voltage(pwm[0], drv), pwm_to_voltage(pwm[1], drv)))
        session.probe.create_subscription(
            JointState, session.topic(interfaces.ENCODER_STATES), on_encoder,
            loop_input(session.mode), raw=True)
    return attach


#: the device watchdog trips a program re-arms after before it gives up on the host
MAX_DEVICE_FAULTS = 20


def _device_faults(session: GraphSession, program):
    """Against a device: the bridge's device task on /diagnostics, which reports a fault
    within milliseconds (:class:`~twolink_core.device.link.FaultWatch`). A watchdog trip
    (this host stalled past the device's 50 ms: on this VM now and then) arms the device
    again (``~/enable``) and interrupts the program, which voids and repeats what the
    fault touched (:meth:`~twolink_core.ident.program.IdentificationProgram.interrupt`);
    the e-stop, or more than :data:`MAX_DEVICE_FAULTS` trips, stops it. Returns the
    check the program's sample handler calls with the sample's graph time."""
    from diagnostic_msgs.msg import DiagnosticArray
    from std_srvs.srv import Trigger

    from twolink_core.device.link import FaultWatch
    watch = FaultWatch()
    pending: list[str] = []
    name = f'{interfaces.BRIDGE_NODE}: device'

    def on_diagnostics(msg) -> None:
        for status in msg.status:
            if status.name != name or status.hardware_id != session.hardware_port:
                continue
            values = {kv.key: kv.value for kv in status.values}
            kind = watch.update(int(values.get('faults', 0)),
                                int(values.get('last_fault_bits', 0)))
            if kind is not None:
                pending.append(kind)
    session.probe.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 10)
    enable = session.probe.create_client(Trigger,
                                         session.topic(f'{interfaces.BRIDGE_NODE}/enable'))

    def check(t: float) -> None:
        while pending:
            kind = pending.pop(0)
            if kind != 'watchdog':
                program.stop(f'the device disarmed ({kind}) at {t:.2f} s')
            elif len(program.interruptions) >= MAX_DEVICE_FAULTS:
                program.stop(f'the device\'s watchdog tripped {MAX_DEVICE_FAULTS + 1} times '
                             '(this host stalls past its 50 ms): run it on a less busy host')
            else:
                eprint(f'[identify] the device\'s watchdog tripped (the host stalled) at '
                       f'{t:.2f} s: armed again, the interrupted part runs again')
                enable.call_async(Trigger.Request())
                program.interrupt(t)
    return check


def run_program(ctx: Context, program, case: str) -> dict:
    """Run an identification ``program`` (``command(t, q, qd)`` -> PWM, ``done``,
    ``total_s()``) in the controller's place through the graph until it is done; returns
    what it saw, {'time', 'position', 'voltage'} (lists, one row per control sample; in
    realtime every encoder sample, and 'answered', how many the program answered). The
    voltage in realtime: against a device the one it reports it applied at the sample's
    tick (``device/terms``, paired by stamp); against the simulated plant the newest
    command at or before the sample (:func:`~twolink_core.ident.program.every_sample`).
    Through QEMU beside a busy core the commands did not say what the motor got: the
    plant driven by them strayed 0.6-1.5 deg from the encoder within 0.3 s of a fast run
    (the virtual MCU's 0.03-0.27), and those runs' friction came out up to 11 % low."""
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    case_dir = os.path.join(ctx.out, case)
    os.makedirs(case_dir, exist_ok=True)
    record = {'time': [], 'position': [], 'voltage': []}
    eprint(f'[{case}] at most {program.total_s():.0f} s of motion')
    # against a device the bridge reports the voltage it applied at each sample
    applied_on = ['driver.report_applied:=true'] if ctx.hardware is not None else []
    with GraphSession(params_file=ctx.params, overrides=[*ctx.set, *applied_on],
                      domain_id=ctx.domain_id, log_dir=os.path.join(case_dir, 'logs'),
                      skip_nodes=(interfaces.CONTROLLER_NODE,), arrangement=ctx.arrangement,
                      hardware=ctx.hardware) as session:
        _program_driver(program, record)(session)
        # realtime: the program answers the newest sample only; the fit takes every
        # sample, with the voltage a device reports it applied (below)
        every = session.record(interfaces.ENCODER_STATES, JointState) \
            if session.mode == 'realtime' else None
        applied = session.record(interfaces.DEVICE_TERMS, Float64MultiArray) \
            if session.hardware is not None else None
        session.start(timeout_s=90.0)
        last = [0.0]

        def finished() -> bool:
            if time.monotonic() - last[0] > 5.0 and record['time']:
                last[0] = time.monotonic()
                where = (f'segment {program.index}/{len(program.segments)}, '
                         if hasattr(program, 'index') else '')
                eprint(f'[{case}] {where}{record["time"][-1]:.0f} s of motion (at most '
                       f'{program.total_s():.0f})')
            return program.done
        # in realtime the program is the control path: the controller's priority (through
        # QEMU beside a busy core it answered 35 % of the samples at normal scheduling and
        # the runs stuck and slipped, 92 % at the controller's in the same hour)
        priority = ctx.scenario().timing.realtime_priority - 10 \
            if session.mode == 'realtime' else 0
        with process_priority(session.probe, priority):
            session.spin_until(finished, 120.0 + 30.0 * program.total_s(), 'the program')
    if every is not None and record['time']:
        from twolink_core.ident.program import every_sample
        first, last = (int(round(x * NS_PER_S)) for x in (record['time'][0],
                                                             record['time'][-1]))
        samples = [(ns, q) for ns, q in _stamped_angles(every) if first <= ns <= last]
        answered = len(record['time'])
        if applied is not None:
            device = pair_device_samples(
                first, last, samples, _applied_volts(m.data for m in applied.messages),
                program.robot.driver)
            t, q, v = device.time + first / NS_PER_S, device.position, device.voltage
        else:
            t, q, v = every_sample([ns / NS_PER_S for ns, _ in samples],
                                   [q for _, q in samples], record['time'],
                                   record['voltage'])
        record = {'time': t.tolist(), 'position': q.tolist(), 'voltage': v.tolist(),
                  'answered': answered}
        eprint(f'[{case}] the program answered {answered} of {len(samples)} samples'
               + ('' if applied is None else
                  f'; {len(t)} with the voltage the device reported applied'))
    return record


def _applied_volts(rows) -> list[tuple[int, bool, tuple]]:
    """(stamp [ns], held, (v1, v2)) of every ``device/terms`` message's data in ``rows``:
    the voltage the device applied at each tick, as :func:`~twolink_core.ident.inertia.
    pair_device_samples` takes it."""
    out = []
    for data in rows:
        stamp, flags, _, values = unpack_terms(data)
        out.append((stamp, bool(flags & TermsFlags.UNDERRUN), values['voltage']))
    return out


def _stamped_angles(recorded) -> list[tuple[int, tuple]]:
    """(stamp [ns], (q1, q2)) of every recorded JointState, in arrival order."""
    from twolink_ros.messages import JOINT_STATE_CODEC
    out = []
    for raw in recorded.raw:
        data = JOINT_STATE_CODEC.decode(raw)
        out.append((data.stamp_ns, tuple(data.position[:2])))
    return out


#: the excitation's reference points on a device: 100 a second, 2 s ahead (200 of the
#: device's 256; it interpolates between them, tl_ref_between). A point a tick 0.25 s
#: ahead (the location's default) held the arm whenever a slow host fell that far behind:
#: the fit was refused three times in four on a slow evening (2026-12-21). Streaming a
#: tenth of the points also spares the host that much work.
EXCITATION_REFERENCE_RATE_HZ = 100.0
EXCITATION_LEAD_S = 2.0
#: the device's watchdog during the excitation: past the lead, so a host silent for
#: less than the lead is ridden out on the points queued (the device keeps its own loop)
EXCITATION_DEVICE_WATCHDOG_S = 2.5
#: graph time between the excitation's trajectory being sent and its start: past the
#: trajectory's lead and the message's way
EXCITATION_START_AFTER_S = EXCITATION_LEAD_S + 1.0


def run_excitation_on_device(ctx: Context, program, case: str):
    """The inertia excitation tracked by the device's own loop (``controller.location
    device``, as the paper closes the loop on the microcontroller): the runner sends the
    program's reference as one ``joint_trajectory``, the trajectory generator streams its
    points (:data:`EXCITATION_REFERENCE_RATE_HZ`) :data:`EXCITATION_LEAD_S` ahead, the
    device's law tracks it, interpolated between them, at every tick of its clock,
    and the encoder samples and the device's terms (the voltage it put out, stamped with
    its tick) are recorded and paired (:func:`~twolink_core.ident.inertia.
    pair_device_samples`). A host that falls behind then thins the record without
    disturbing the motion, unless it stalls past the lead: the device holds its last
    point, which the record counts. Driving the excitation from this process instead (the
    program in the controller's place, :func:`run_program`) put its stalls into the
    motion and the fit took the voltage it commanded as the one applied: beside a busy
    core the inertias came out up to 128 % off, once the whole fit was lost."""
    from builtin_interfaces.msg import Duration
    from rclpy.duration import Duration as WaitDuration
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from trajectory_msgs.msg import JointTrajectory
    from trajectory_msgs.msg import JointTrajectoryPoint

    from twolink_core.ident.inertia import excitation_points
    from twolink_core.ident.program import HANGING
    case_dir = os.path.join(ctx.out, case)
    os.makedirs(case_dir, exist_ok=True)
    # the device's loop, holding the hanging pose until the excitation starts from it
    hold = ['controller.location:=device', 'trajectory.kind:=step',
            f'timing.trajectory_rate_hz:={EXCITATION_REFERENCE_RATE_HZ!r}',
            f'trajectory.lead_s:={EXCITATION_LEAD_S!r}',
            f'controller.device_watchdog_s:={EXCITATION_DEVICE_WATCHDOG_S!r}',
            *(f'trajectory.{joint}.{end}:={HANGING[j]!r}'
              for j, joint in enumerate(interfaces.JOINT_NAMES)
              for end in ('initial_rad', 'target_rad'))]
    eprint(f'[{case}] {program.total_s():.0f} s of motion, the loop on the device')
    with GraphSession(params_file=ctx.params, overrides=[*ctx.set, *hold],
                      domain_id=ctx.domain_id, log_dir=os.path.join(case_dir, 'logs'),
                      arrangement=ctx.arrangement, hardware=ctx.hardware) as session:
        states = session.record(interfaces.ENCODER_STATES, JointState)
        terms = session.record(interfaces.DEVICE_TERMS, Float64MultiArray)
        pub = session.publisher(interfaces.JOINT_TRAJECTORY, JointTrajectory)
        session.start(timeout_s=90.0)
        session.spin_until(lambda: pub.get_subscription_count() >= 1 and len(states) > 0,
                           30.0, 'the trajectory generator and the first encoder sample')
        start_ns = states.last_stamp_ns() + int(EXCITATION_START_AFTER_S * NS_PER_S)
        msg = JointTrajectory()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(start_ns, NS_PER_S)
        msg.joint_names = list(interfaces.JOINT_NAMES)
        for point in excitation_points(program):
            sec, nsec = divmod(int(round(point['time_s'] * NS_PER_S)), NS_PER_S)
            msg.points.append(JointTrajectoryPoint(
                positions=list(point['positions']), velocities=list(point['velocities']),
                accelerations=list(point['accelerations']),
                time_from_start=Duration(sec=sec, nanosec=nsec)))
        pub.publish(msg)
        if not pub.wait_for_all_acked(WaitDuration(seconds=30)):
            raise RuntimeError(f'{interfaces.JOINT_TRAJECTORY} not acknowledged by the '
                               'trajectory generator within 30 s')
        end_ns = start_ns + int(round(program.total_s() * NS_PER_S))
        session.run_until_sim_time(
            end_ns / NS_PER_S, 120.0 + 3.0 * program.total_s(),
            _progress(case, end_ns / NS_PER_S, time.monotonic()),
            clock_topic=interfaces.ENCODER_STATES)
    return pair_device_samples(start_ns, end_ns, _stamped_angles(states),
                               _applied_volts(m.data for m in terms.messages),
                               ctx.scenario().believed_robot.driver)


def identify_friction(ctx: Context, plan=None):
    """Friction (both joints, eq. 42, all eight parameters) and gravity with gravity on,
    through the graph (:mod:`twolink_core.ident`): (the result, the record, a summary).
    Raises RuntimeError when the program stopped or a parameter could not be found."""
    from twolink_core.ident import fit as ident_fit
    from twolink_core.ident import program as ident_program
    from twolink_core.ident import trial as ident_trial
    scenario = ctx.scenario()
    nominal = scenario.believed_robot
    plan = plan or ctx.plan or ident_program.IdentificationPlan()
    program = ident_program.IdentificationProgram(plan, nominal, scenario.timing.control_period_s)
    eprint(f'[identify] {len(program.segments)} segments')
    record = run_program(ctx, program, 'identify')
    if program.failure:
        raise RuntimeError(f'identification stopped: {program.failure}; no parameter '
                           'file written')
    rec = ident_program.Record(np.array(record['time']), np.array(record['position']),
                               np.array(record['voltage']), program.segments)
    case_dir = os.path.join(ctx.out, 'identify')
    np.savez(os.path.join(case_dir, 'record.npz'), time=rec.time, position=rec.position,
             voltage=rec.voltage)
    with open(os.path.join(case_dir, 'segments.json'), 'w') as stream:
        json.dump([seg.to_dict() for seg in rec.segments], stream, default=float)
    result = ident_fit.analyze(rec, nominal, plan)
    out = {'identification': result.to_dict(), 'problems': result.problems,
           'seconds': float(rec.time[-1]) if len(rec.time) else 0.0,
           'device_faults_repeated': len(program.interruptions),
           'errors_percent': ident_trial.errors_percent(result, scenario.robot)}
    if any(f is None for f in result.friction[:len(plan.joints)]) or \
            not all(math.isfinite(x) for x in result.gravity_nm):
        raise RuntimeError('identification incomplete: ' + '; '.join(result.problems[-3:]))
    out['plot'] = os.path.join(ctx.out, 'identified_friction.png')
    truth = scenario.robot
    plots.identified_friction(out['identification']['runs'], result.friction,
                              [truth.friction.joint1, truth.friction.joint2], out['plot'])
    return result, rec, out


def write_identified(ctx: Context, sections: list[dict], comments: list[str]) -> str:
    """``<out>/identified.yaml``: the user's parameter file (and ``--set``) with the
    identified ``/**/controller`` sections merged in, ``comments`` at its top."""
    from twolink_core.parameter_file import dump_parameter_file
    from twolink_core.parameter_file import load_parameter_file
    from twolink_core.parameter_file import node_key
    from twolink_core.parameter_file import with_overrides
    data = load_parameter_file(ctx.params) if ctx.params else None
    data = with_overrides(data, ctx.set)
    key = node_key(interfaces.CONTROLLER_NODE)
    for section in sections:
        data[key] = _merged(data.get(key, {}), section)
    path = os.path.join(ctx.out, 'identified.yaml')
    with open(path, 'w') as stream:
        for comment in comments:             # what a reader of the file should know
            stream.write(f'# {comment}\n')
        stream.write(dump_parameter_file(data))
    return path


def _merged(old: dict, new: dict) -> dict:
    out = dict(old)
    for k, v in new.items():
        out[k] = _merged(out.get(k, {}), v) if isinstance(v, dict) and \
            isinstance(out.get(k), dict) else v
    return out


def identify(ctx: Context) -> dict:
    """``twolink experiment friction-id``: :func:`identify_friction`, ``identified.yaml``
    for ``--params``, and the paper's bench variant beside it."""
    from twolink_core.ident import fit as ident_fit
    result, _, out = identify_friction(ctx)
    nominal = ctx.scenario().believed_robot
    out['params_file'] = write_identified(
        ctx, [ident_fit.controller_section(ident_fit.identified_robot(nominal, result))],
        [u.text() for u in result.unresolved_vs])
    out['bench'] = friction_bench(ctx)
    return out


#: admittance: the arm at (-90, 90) deg (holding it takes 36 of 255 counts a joint, so
#: a push does not saturate a motor, as it does at the 60 deg set point's (-30, 60)),
#: 3 N down at the tip (three times the static friction at the joints) from 3 s for 3 s
ADMITTANCE_POSE_RAD = (-math.pi / 2.0, math.pi / 2.0)
ADMITTANCE_PUSH_N = (0.0, -3.0)
ADMITTANCE_PUSH_AT_S, ADMITTANCE_PUSH_FOR_S, ADMITTANCE_SECONDS = 3.0, 3.0, 9.0
#: the issue's aims: the estimate 100 ms after the step, the steady offset against
#: F / K, the limit cycle's peak to peak against F / K, the return 2 s after the release
ADMITTANCE_AIMS = {'estimate_error_percent': 10.0, 'steady_error_percent': 10.0,
                   'steady_peak_to_peak_share': 0.1, 'returned_within_m': 1e-3}


def admittance_defaults() -> list[str]:
    """The admittance experiment's settings, which ``--set`` may change."""
    from twolink_core.control.admittance import ADMITTANCE_STANDSTILL_BAND_RAD
    return ['controller.mode:=admittance', 'controller.observer_gain_per_s:=50.0',
            'controller.compensator.standstill_error_band_rad:='
            f'{ADMITTANCE_STANDSTILL_BAND_RAD}',
            'trajectory.kind:=step',
            f'trajectory.joint1.target_rad:={ADMITTANCE_POSE_RAD[0]}',
            f'trajectory.joint2.target_rad:={ADMITTANCE_POSE_RAD[1]}',
            f'plant.push_force_n:={list(ADMITTANCE_PUSH_N)}',
            f'plant.push_start_s:={ADMITTANCE_PUSH_AT_S}',
            f'plant.push_duration_s:={ADMITTANCE_PUSH_FOR_S}']


def _wrench_records(record: dict):
    """The probe records the controller's tip force estimate and what its virtual system
    took and admitted (the bag has the loop's topics only)."""
    def attach(session: GraphSession) -> None:
        from geometry_msgs.msg import WrenchStamped
        from sensor_msgs.msg import JointState
        record['estimate'] = session.record(interfaces.TIP_WRENCH_ESTIMATE, WrenchStamped)
        record['taken'] = session.record(interfaces.ADMITTANCE_WRENCH, WrenchStamped)
        record['admitted'] = session.record(interfaces.ADMITTANCE_REFERENCE, JointState)
    return attach


def _by_stamp(t_ns, messages, values) -> np.ndarray:
    """(n, 2) rows of ``values(msg)`` at the sample of each message's stamp (NaN where
    none came)."""
    from twolink_ros.messages import stamp_to_ns
    out = np.full((len(t_ns), 2), np.nan)
    for msg in messages:
        k = int(np.searchsorted(t_ns, stamp_to_ns(msg.header.stamp)))
        if k < len(t_ns):
            out[k] = values(msg)
    return out


def admittance(ctx: Context) -> dict:
    """The paper's future work, an admittance-type control: the arm in mode admittance
    (twolink_core.control.admittance) yields to a push at the tip it estimates without
    a sensor, and comes back after it; force against displacement, estimate against
    the applied force, the return, each beside the issue's aim."""
    from twolink_core.control.admittance import push_response
    from twolink_core.model.kinematics import forward
    defaults = admittance_defaults()
    scenario = build_scenario(ctx.params, [*defaults, *ctx.set])
    record = {}
    res = run_case(ctx, 'admittance', [], ctx.seconds or ADMITTANCE_SECONDS,
                   driver=_wrench_records(record), defaults=tuple(defaults))
    sig = res.signals
    arm, plant = scenario.robot.arm, scenario.plant
    links = (arm.link1_length_m, arm.link2_length_m)
    tip = np.stack(forward(sig.position[:, 0], sig.position[:, 1], *links), axis=1)
    nominal = np.stack(forward(sig.reference_position[:, 0], sig.reference_position[:, 1],
                               *links), axis=1)
    offset = tip - nominal
    t_ns = np.round(sig.time * NS_PER_S).astype(np.int64)

    def force(msg):
        return msg.wrench.force.x, msg.wrench.force.y

    estimate = _by_stamp(t_ns, record['estimate'].messages, force)
    taken = _by_stamp(t_ns, record['taken'].messages, force)
    admitted_q = _by_stamp(t_ns, record['admitted'].messages, lambda m: m.position)
    admitted = np.stack(forward(admitted_q[:, 0], admitted_q[:, 1], *links), axis=1) - nominal
    cfg = scenario.controller.admittance
    start, end = plant.push_start_s, plant.push_start_s + plant.push_duration_s
    push = tuple(plant.push_force_n)
    response = push_response(sig.time, offset, estimate, push,
                             (cfg.x.stiffness_n_per_m, cfg.y.stiffness_n_per_m), start, end)
    applied = np.zeros_like(offset)
    applied[(sig.time >= start) & (sig.time < end)] = push
    plot = os.path.join(ctx.out, 'admittance.png')
    plots.admittance(sig.time, applied, estimate, offset, response.expected_offset_m, plot,
                     taken=taken, admitted=admitted)
    return {'response': response.to_dict(), 'aims': ADMITTANCE_AIMS, 'plot': plot,
            'admittance': cfg.to_dict(), 'pose_rad': list(ADMITTANCE_POSE_RAD),
            'observer_gain_per_s': scenario.controller.observer_gain_per_s,
            # samples with the virtual system's force and admitted reference (plotted)
            'samples_taken': int(np.isfinite(taken[:, 0]).sum()),
            'samples_admitted': int(np.isfinite(admitted[:, 0]).sum())}


EXPERIMENTS = {'setpoint': setpoint, 'tracking': tracking,
               'inverse-dynamics': inverse_dynamics, 'friction-id': identify,
               'friction-bench': friction_bench, 'admittance': admittance}
#: the paper's own experiments ('paper' runs these): the bench friction identification
PAPER = {'setpoint': setpoint, 'tracking': tracking, 'inverse-dynamics': inverse_dynamics,
         'friction-id': friction_bench}


def run(name: str, ctx: Context) -> dict:
    """Run experiment ``name`` (or 'paper': the paper's) and write its summary."""
    os.makedirs(ctx.out, exist_ok=True)
    table = PAPER if name == 'paper' else EXPERIMENTS
    names = list(PAPER) if name == 'paper' else [name]
    with analysis_process() as analyses:
        ctx.analyses = analyses
        try:
            summary = {n: table[n](ctx) for n in names}
        finally:
            ctx.analyses = None
    if 'friction-bench' in summary:                 # the paper's claim reads it there
        summary['friction-id'] = summary.pop('friction-bench')
    summary['claims'] = paper.claims(summary)
    with open(os.path.join(ctx.out, 'summary.json'), 'w') as stream:
        json.dump(summary, stream, indent=2, default=float)
    summary['report'] = paper.write_report(ctx.out, summary)
    return summary
