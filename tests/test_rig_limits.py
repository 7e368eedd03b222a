"""One source of truth for the rig's limits: the controller's goal box and both safety layers read RigLimits."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from services.controller.config import ControllerConfig
from services.core.rig_limits import RigLimits, real_rig, twin_rig
from services.robot_io.twin import TwinConfig
from services.robot_io.ur5.backend import UR5Robot
from services.robot_io.ur5.config import UR5Config
from schemas.tasks import task_spec


def test_the_workspace_floor_is_never_below_the_table_nor_within_its_clearance():
    for rig in (twin_rig("2d"), twin_rig("3d"), real_rig(), RigLimits()):
        assert rig.workspace_min_m[2] >= rig.table_z_m + rig.table_clearance_m
    assert real_rig().table_clearance_m > 0  # a real gripper is not driven into the table
    with pytest.raises(ValidationError, match="above the table plane"):
        RigLimits(workspace_min_m=(-0.5, -0.5, -0.01))
    with pytest.raises(ValidationError, match="0.01 m above the table plane"):
        RigLimits(workspace_min_m=(-0.5, -0.5, 0.005), table_clearance_m=0.01)
    with pytest.raises(ValidationError, match="not below its high corner"):
        RigLimits(workspace_min_m=(0.0, 0.0, 0.0), workspace_max_m=(1.0, -1.0, 1.0))
    with pytest.raises(ValidationError, match="extra"):
        RigLimits(max_speed=1.0)  # a mistyped limit is an error, not a default


@pytest.mark.parametrize("task", ["2d", "3d", "real2d"])
def test_controller_and_twin_use_the_same_box(task):
    rig = twin_rig(task)
    assert ControllerConfig(task=task).workspace() == (rig.workspace_min_m, rig.workspace_max_m)
    twin = TwinConfig(task=task)
    safety = twin.safety_limits()
    assert (safety.workspace_min_m, safety.workspace_max_m) == (rig.workspace_min_m, rig.workspace_max_m)
    assert (safety.max_linear_m_s, safety.max_angular_rad_s) == (rig.max_linear_m_s, rig.max_angular_rad_s)
    assert (safety.min_separation_m, safety.max_separation_m) == pytest.approx(rig.separation_m(twin.dlo.length_m))


def test_the_ur5_takes_its_limits_and_separation_from_the_rig():
    rig = real_rig().model_copy(update={"max_linear_m_s": 0.03})
    robot = UR5Robot(UR5Config(limits=rig, object_length_m=0.6), task_spec("real2d"))
    assert robot.limits.max_linear_m_s == 0.03
    assert (robot.limits.min_separation_m, robot.limits.max_separation_m) == pytest.approx((0.06, 0.552))
    assert robot.limits.workspace_min_m[2] == rig.table_clearance_m == 0.01  # the floor 1 cm above the table
