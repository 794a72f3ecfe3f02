"""The hand model (``HandModel``) the grasp pipeline uses for each arm model's gripper.

Every model's boxes are measured from its description (``world.arms.HandGeometry``), except the panda's: its
hand-fitted boxes are the ones bench/bench_execution.py's placed-where-scored rates and the paper scenarios'
allocations were measured with, and agree with its description on the opening (80 mm) and on where the pads and
palm end to within 4 mm (tests/test_arm_models.py).
"""

from __future__ import annotations

from grasping.candidates import HandModel
from scenarios.schema import ArmModelName, GripperSpec
from world.arms import MODELS, arm_model


def hand_for(gripper: GripperSpec, model: ArmModelName | str = "panda") -> HandModel:
    """The hand model of a teammate's gripper: its model's hand, the jaws open to the narrower of the gripper's
    range and the scenario's ``max_opening``."""
    measured = arm_model(model)
    opening = min(float(gripper.max_opening), measured.max_opening)
    if MODELS[model].fitted_hand:
        return HandModel(max_opening=opening)
    g = measured.hand
    return HandModel(
        max_opening=opening, finger_width=g.finger_width, finger_thickness=g.finger_thickness,
        pad_depth=g.pad_depth, fingertip=g.fingertip, palm_front=g.palm_front, palm_width=g.palm_width,
        palm_thickness=g.palm_thickness, palm_depth=g.palm_depth, wrist_thickness=g.wrist_thickness,
        wrist_width=g.wrist_width, wrist_depth=g.wrist_depth,
    )
