"""Configuration objects: defaults from the paper, validation that names field and value."""
import math

import pytest
import yaml

from twolink_core.errors import ParameterError
from twolink_core.model.params import ArmParams
from twolink_core.model.params import MotorParams
from twolink_core.model.params import RobotParams
from twolink_core.sim.simulation import Scenario
from twolink_core.timing.rates import LoopTiming


def test_paper_defaults():
    robot = RobotParams()
    assert robot.arm.link1_length_m == 0.260
    assert robot.arm.link2_length_m == 0.230
    assert robot.arm.gravity_m_s2 == 9.8062
    assert robot.motor.stall_torque_nm == 1.5
    assert robot.motor.gear_ratio == 100.0
    assert robot.encoder.counts_per_rev == 6533
    # aluminium bar 260 x 30 x 10 mm
    assert robot.arm.bar_mass_kg(0.26) == pytest.approx(2700 * 0.26 * 0.03 * 0.01)


@pytest.mark.parametrize('field,value', [
    ('link1_length_m', -0.1), ('link2_length_m', 0.0), ('link_density_kg_m3', math.nan),
    ('gravity_m_s2', math.inf), ('elbow_motor_mass_kg', -1.0), ('link1_length_m', 'long'),
])
def test_invalid_arm_value_names_field_and_value(field, value):
    with pytest.raises(ParameterError) as err:
        ArmParams(**{field: value})
    assert field in str(err.value)
    assert repr(value) in str(err.value) or str(value) in str(err.value)


def test_zero_gear_ratio_rejected():
    with pytest.raises(ParameterError, match='gear_ratio=0.0'):
        MotorParams(gear_ratio=0.0)


def test_nested_error_carries_dotted_path():
    with pytest.raises(ParameterError, match=r'arm\.link1_length_m'):
        RobotParams.from_dict({'arm': {'link1_length_m': -1}})
    with pytest.raises(ParameterError, match=r'friction\.joint2\.fs_pos'):
        RobotParams.from_dict({'friction': {'joint2': {'fs_pos': 0.1, 'fc_pos': 0.2}}})


def test_unknown_key_rejected():
    with pytest.raises(ParameterError, match='motor.gear_ration.*unknown parameter'):
        RobotParams.from_dict({'motor': {'gear_ration': 50}})


def test_yaml_round_trip(tmp_path):
    scenario = Scenario()
    path = tmp_path / 'scenario.yaml'
    path.write_text(yaml.safe_dump(scenario.to_dict()))
    assert Scenario.from_yaml(str(path)) == scenario


def test_loop_timing_divisors():
    timing = LoopTiming(plant_rate_hz=1000, control_rate_hz=500, trajectory_rate_hz=100)
    assert timing.control_divisor == 2 and timing.trajectory_divisor == 10
    assert timing.plant_period_ns == 1_000_000
    with pytest.raises(ParameterError, match='control_rate_hz'):
        LoopTiming(plant_rate_hz=1000, control_rate_hz=300)
    with pytest.raises(ParameterError, match='control_rate_hz'):
        LoopTiming(plant_rate_hz=1000, control_rate_hz=2000)
