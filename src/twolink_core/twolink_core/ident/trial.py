"""Identification tried on plants the program does not know (no ROS): the plants the
tests and ``benchmarks/identification_plans.py`` draw, the offline run, and the
errors against the plant's truth."""
from __future__ import annotations

import numpy as np

from twolink_core.errors import ParameterError
from twolink_core.ident import fit
from twolink_core.ident import program
from twolink_core.model.dynamics import ArmModel
from twolink_core.model.dynamics import gravity_moments
from twolink_core.model.params import StribeckParams
from twolink_core.sim.simulation import Scenario


def random_plant(seed: int, masses: bool = True, flat_dip: float | None = None) -> Scenario:
    """A scenario whose plant has every friction parameter of both joints scaled at random
    by 0.7-1.3 (each side on its own) and, with ``masses``, the link density and elbow
    motor by 0.85-1.15 and a 0-100 g payload; the controller's model is the nominal arm
    (Table 2). ``flat_dip``: every side's Fc that share below its Fs (a nearly flat
    Stribeck dip, as a worn or lubricated gearbox shows)."""
    rng = np.random.default_rng(seed)
    base = Scenario(duration_s=1.0)
    robot = base.robot
    while True:                       # redraw a side whose Fs fell below its Fc
        try:
            joints = {name: StribeckParams(**{k: v * rng.uniform(0.7, 1.3) for k, v in
                                              getattr(robot.friction, name).to_dict().items()})
                      for name in ('joint1', 'joint2')}
            break
        except ParameterError:
            continue
    if flat_dip is not None:
        joints = {name: StribeckParams(**{**p.to_dict(), **{
            f'fc_{side}': getattr(p, f'fs_{side}') * (1.0 - flat_dip) for side in ('pos', 'neg')}})
            for name, p in joints.items()}
    arm = robot.arm
    if masses:
        arm = arm.replace(link_density_kg_m3=arm.link_density_kg_m3 * rng.uniform(0.85, 1.15),
                          elbow_motor_mass_kg=arm.elbow_motor_mass_kg * rng.uniform(0.85, 1.15),
                          payload_mass_kg=rng.uniform(0.0, 0.1))
    plant = robot.replace(friction=robot.friction.replace(**joints), arm=arm)
    return base.replace(robot=plant, controller_model=robot)


def identify_offline(scenario: Scenario, plan: program.IdentificationPlan | None = None
                     ) -> tuple[fit.IdentificationResult, program.Record]:
    """The program against the scenario's plant offline, analysed with the nominal model
    (what the program believes)."""
    plan = plan or program.IdentificationPlan()
    prog = program.IdentificationProgram(plan, scenario.believed_robot,
                                         scenario.timing.control_period_s)
    record = program.run_offline(prog, scenario)
    return fit.analyze(record, scenario.believed_robot, plan), record


def errors_percent(result: fit.IdentificationResult, robot) -> dict:
    """Percent error of every identified number against a (simulated) plant's truth
    ``robot``: ``gravity_theta1/2`` and ``jointN.<eq. 42 name>``."""
    truth = gravity_moments(ArmModel.from_params(robot.arm, robot.motor))
    out = {f'gravity_theta{i + 1}': 100.0 * (result.gravity_nm[i] - truth[i]) / truth[i]
           for i in (0, 1)}
    for j, fitted in enumerate(result.friction):
        if fitted is None:
            continue
        true = robot.friction.joint(j)
        for name, value in fitted.to_dict().items():
            out[f'joint{j + 1}.{name}'] = 100.0 * (value - getattr(true, name)) / \
                getattr(true, name)
    return out
