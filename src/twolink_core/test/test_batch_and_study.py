"""The compiled batch loop equals the scalar closed loop; studies build and run as stated."""
import dataclasses

import numpy as np
import pytest

from twolink_core.control.controller import ControllerConfig
from twolink_core.control.pid import PidGains
from twolink_core.control.trajectory import TrajectoryConfig
from twolink_core.errors import ParameterError
from twolink_core.model.params import FrictionParams
from twolink_core.model.params import RobotParams
from twolink_core.sim import batch
from twolink_core.sim.simulation import PlantConfig
from twolink_core.sim.simulation import Scenario
from twolink_core.sim.simulation import simulate
from twolink_core.studies import study
from twolink_core.timing.rates import LoopTiming


def _variants():
    yield Scenario(duration_s=1.0)
    yield Scenario(duration_s=1.0, controller=ControllerConfig(mode='pid'))
    yield Scenario(duration_s=1.0, trajectory=TrajectoryConfig(kind='sinusoid'),
                   controller=ControllerConfig(mode='pid_friction_feedforward'))
    yield Scenario(duration_s=1.0, trajectory=TrajectoryConfig(kind='move'),
                   timing=LoopTiming(control_rate_hz=500.0, trajectory_rate_hz=100.0),
                   plant=PlantConfig(substeps=3))
    yield Scenario(duration_s=1.0, robot=RobotParams(friction=FrictionParams(model='none')),
                   controller=ControllerConfig(
                       joint1=PidGains(p=80.0, antiwindup_strategy='conditional_integration'),
                       joint2=PidGains(antiwindup_strategy='none')))
    comp = ControllerConfig().compensator
    for source in ('measured', 'desired'):
        yield Scenario(duration_s=1.0, trajectory=TrajectoryConfig(kind='sinusoid'),
                       controller=ControllerConfig(
                           compensator=dataclasses.replace(comp, velocity_source=source)))


@pytest.mark.parametrize('scenario', list(_variants()))
def test_batch_equals_scalar_loop_bit_for_bit(scenario):
    ref = simulate(scenario)
    out = batch.simulate_batch([scenario])
    assert np.array_equal(out.position[0], ref.position)
    assert np.array_equal(out.voltage[0], ref.voltage)
    assert np.array_equal(out.reference[0], ref.reference_position)


def test_arms_of_one_batch_are_independent():
    """Different gains and plants side by side: each arm equals its own scalar run."""
    scenarios = [Scenario(duration_s=0.8, controller=ControllerConfig(
        joint1=PidGains(p=p))) for p in (5.0, 30.0, 120.0)]
    scenarios.append(study.apply(scenarios[0], 'plant_mass_error_pct', 40.0))
    out = batch.simulate_batch(scenarios, record_period_s=0.01)
    for i, scen in enumerate(scenarios):
        ref = simulate(scen)
        assert np.array_equal(out.position[i], ref.position[::10])
        err = np.abs(ref.reference_position - ref.position)
        assert np.allclose(out.rmse_rad[i], np.sqrt(np.mean(err ** 2, axis=0)), rtol=1e-12)
        assert np.array_equal(out.max_error_rad[i], err.max(axis=0))
        assert np.array_equal(out.final_position_rad[i], ref.position[-1])


def test_scalar_metric_path_matches_the_compiled_one():
    scen = Scenario(duration_s=1.0, trajectory=TrajectoryConfig(kind='sinusoid'))
    compiled = study.run_study([study.StudyArm({}, scen)])
    metrics, *_ = study.scalar_metrics(scen, 10, 0.5)
    for name, values in metrics.items():                 # one definition: equal bits
        assert np.array_equal(compiled.metrics[name][0], values), name


def test_without_numba_the_same_functions_run_as_python():
    """NUMBA_DISABLE_JIT=1: the kernel's Python source itself equals the scalar loop."""
    import os
    import subprocess
    import sys
    code = ('import numpy as np\n'
            'from twolink_core.sim import batch\n'
            'from twolink_core.sim.simulation import Scenario, simulate\n'
            'from twolink_core.control.trajectory import TrajectoryConfig\n'
            's = Scenario(duration_s=0.1, trajectory=TrajectoryConfig(kind="sinusoid"))\n'
            'assert np.array_equal(batch.simulate_batch([s]).position[0], '
            'simulate(s).position)\n'
            'from twolink_core.loop import kernel\n'
            'print(kernel.numba.config.DISABLE_JIT)\n')
    res = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=120, env=dict(os.environ, NUMBA_DISABLE_JIT='1'))
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == '1'


def test_batch_refuses_what_it_cannot_run():
    lugre = Scenario(duration_s=0.1, robot=RobotParams(friction=FrictionParams(model='lugre')))
    with pytest.raises(ParameterError, match='friction.model'):
        batch.simulate_batch([lugre])
    with pytest.raises(ParameterError, match='duration_s'):
        batch.simulate_batch([Scenario(duration_s=0.1), Scenario(duration_s=0.2)])
    with pytest.raises(ParameterError, match='record_period_s'):
        batch.simulate_batch([Scenario(duration_s=0.1)], record_period_s=0.0015)


def test_lugre_arms_run_through_the_scalar_simulator():
    lugre = Scenario(duration_s=0.3, plant=PlantConfig(substeps=10),
                     robot=RobotParams(friction=FrictionParams(model='lugre')))
    arms = [study.StudyArm({}, lugre)]
    res = study.run_study(arms, threads=1)
    assert res.scalar_arms == 1 and res.compiled_arms == 0
    assert np.all(np.isfinite(res.metrics['rmse_deg']))


@pytest.mark.parametrize('text, name, values', [
    ('controller.joint1.p=1:3:3', 'controller.joint1.p', (1.0, 2.0, 3.0)),
    ('plant_friction_error_pct=-10,0,10', 'plant_friction_error_pct', (-10.0, 0.0, 10.0)),
    ('duration_s=2:2:1', 'duration_s', (2.0,)),
])
def test_parse_sweep(text, name, values):
    assert study.parse_sweep(text) == study.Sweep(name, values)


@pytest.mark.parametrize('text', ['p', '=1:2:3', 'a=1:2', 'a=1:2:0', 'a=x', 'a=1,nan'])
def test_parse_sweep_refuses_with_the_flag_named(text):
    with pytest.raises(ParameterError, match='--sweep'):
        study.parse_sweep(text)


def test_apply_paths_true_prefix_and_mismatch_knobs():
    base = Scenario()
    gain = study.apply(base, 'controller.joint1.p', 42.0)
    assert gain.controller.joint1.p == 42.0 and gain.controller_model is None
    both = study.apply(base, 'robot.arm.payload_mass_kg', 0.3)
    assert both.believed_robot.arm.payload_mass_kg == 0.3        # the controller knows
    hidden = study.apply(base, 'true.robot.arm.payload_mass_kg', 0.3)
    assert hidden.robot.arm.payload_mass_kg == 0.3
    assert hidden.believed_robot.arm.payload_mass_kg == 0.0      # ... or it does not
    fr = study.apply(base, 'plant_friction_error_pct', 50.0)
    assert fr.robot.friction.joint1.fc_pos == pytest.approx(
        1.5 * base.robot.friction.joint1.fc_pos)
    assert fr.believed_robot == base.robot
    assert fr.controller.compensator == base.controller.compensator
    assert study.apply(base, 'plant.substeps', 4.0).plant.substeps == 4
    for name, value, needle in (('controller.joint1.nope', 1.0, 'unknown parameter'),
                                ('controller.joint1', 1.0, 'unknown parameter'),
                                ('controller.joint1.p', -1.0, 'controller.joint1.p'),
                                ('true.controller.mode', 1.0, 'robot'),
                                ('plant_mass_error_pct', -100.0, '-100')):
        with pytest.raises(ParameterError, match=needle):
            study.apply(base, name, value)


def test_monte_carlo_is_seeded_and_keeps_the_controller_model():
    base = Scenario(duration_s=0.2)
    mc = study.MonteCarlo(count=5, seed=7)
    a = study.build_arms(base, [study.parse_sweep('controller.joint1.p=10,20')], mc)
    b = study.build_arms(base, [study.parse_sweep('controller.joint1.p=10,20')], mc)
    assert len(a) == 10
    assert [x.inputs for x in a] == [x.inputs for x in b]
    assert all(x.scenario.believed_robot == base.robot for x in a)
    assert len({x.scenario.robot for x in a}) == 10
    with pytest.raises(ParameterError, match='mass_sd_pct'):
        study.MonteCarlo(count=1, mass_sd_pct=80.0)
    with pytest.raises(ParameterError, match='study size'):
        study.build_arms(base, [study.parse_sweep('controller.joint1.p=1:2:1001')],
                         study.MonteCarlo(count=1000))


def test_study_table_has_a_row_per_arm_and_reports_progress():
    seen = []
    arms = study.build_arms(Scenario(duration_s=0.5),
                            [study.parse_sweep('controller.joint1.p=5:50:4')],
                            study.MonteCarlo(count=3))
    res = study.run_study(arms, chunk_arms=5, progress=seen.append)
    cols = res.columns()
    assert res.n_arms == 12 and len(cols['rmse_deg_j1']) == 12
    assert cols['controller.joint1.p'].tolist() == [5.0] * 3 + [20.0] * 3 + [35.0] * 3 + [50.0] * 3
    assert [p.done for p in seen] == [5, 10, 12]
    assert res.position.shape == (12, 50, 2)
