"""L298N driver and DC gearmotor models, per joint (paper sections 4.1 and 5).

PWM command in counts -> integer duty clamped to [-255, 255] -> average bridge voltage
(duty / 255 of the 12 V supply, sign = direction) -> motor torque at the output shaft with
back-EMF, ``tau = k_t (V - k_e w) / R`` (:class:`~twolink_core.model.params.MotorParams`).
"""
from __future__ import annotations

from twolink_core.loop import kernel
from twolink_core.model.params import DriverParams
from twolink_core.model.params import MotorParams


def pwm_to_duty(pwm_counts: float, driver: DriverParams) -> int:
    """Signed integer duty the timer can produce: clamp, then round half away from zero
    (:func:`twolink_core.loop.kernel.pwm_duty`)."""
    return int(kernel.pwm_duty(pwm_counts, float(driver.pwm_max_counts)))


def duty_to_voltage(duty: int, driver: DriverParams) -> float:
    """Average bridge output voltage for a signed integer duty."""
    return kernel.duty_voltage(duty, driver.supply_voltage_v, float(driver.pwm_max_counts))


def pwm_to_voltage(pwm_counts: float, driver: DriverParams) -> float:
    """What the bridge puts on the motor for a PWM command (clamped, integer duty)."""
    return duty_to_voltage(pwm_to_duty(pwm_counts, driver), driver)


def motor_torque(voltage_v: float, speed_rad_s: float, motor: MotorParams) -> float:
    """Output-shaft torque of the motor at terminal voltage and output speed [N*m]."""
    return motor.torque_per_volt * (voltage_v - motor.back_emf_v_s_rad * speed_rad_s)


def voltage_for_torque(torque_nm: float, speed_rad_s: float, motor: MotorParams) -> float:
    """Inverse of :func:`motor_torque`: terminal voltage that gives a torque at a speed."""
    return torque_nm / motor.torque_per_volt + motor.back_emf_v_s_rad * speed_rad_s
