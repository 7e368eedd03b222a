"""The Foxglove layout of a rig (deploy/foxglove/dlo-layout.json is the one of rig sim, task 2d), built with the
SDK's layout types: the shape against the goal in 3D, the task error, the commands per DoF, the controller's
status. `dlo foxglove layout --rig R --task T` writes another rig's or task's."""

from __future__ import annotations

import json

import foxglove.layouts as fl

from schemas import keys
from schemas.tasks import task_spec
from services.foxglove.channels import SCENE_SUFFIX
from services.foxglove.scene import FRAME


def path(key: str, field: str) -> str:
    """A message path of `field` on topic `key` (quoted: dlo keys do not start with a slash)."""
    return f'"{key}".{field}'


def dlo_layout(rig: str = keys.DEFAULT_RIG, task: str = "2d") -> fl.Layout:
    status, command = keys.CONTROLLER_STATUS.on(rig), keys.ROBOT_COMMAND.on(rig)
    scene = fl.ThreeDeePanel(title="shape (blue) against the goal (green), ends (orange)", config=fl.ThreeDeeConfig(
        follow_tf=FRAME, fixed_frame=FRAME, follow_mode="follow-none",
        topics={f"dlo/{rig}/{SCENE_SUFFIX}": fl.BaseRendererSceneUpdateTopicSettings(visible=True)},
        layers={"grid": fl.BaseRendererGridLayerSettings(frame_id=FRAME, size=2, divisions=20)}))
    error = fl.PlotPanel(title="task error ‖Δx‖ (m)", config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=path(status, "task_error_m"), label="task error, m")], show_legend=True,
        x_axis_val="timestamp"))
    commands = fl.PlotPanel(title="commands ṙ (m/s, rad/s)", config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=path(command, f"r_dot[{i}]"), label=name)
               for i, name in enumerate(task_spec(task).dof_names)], show_legend=True, x_axis_val="timestamp"))
    raw = fl.RawMessagesPanel(title="controller status", config=fl.RawMessagesConfig(topic_path=f'"{status}"'))
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=1, content=scene),
        fl.SplitItem(proportion=1, content=fl.SplitContainer(direction="column", items=[
            fl.SplitItem(proportion=1, content=error), fl.SplitItem(proportion=1, content=commands),
            fl.SplitItem(proportion=1, content=raw)]))]))


def layout_json(rig: str = keys.DEFAULT_RIG, task: str = "2d") -> str:
    """The layout as the file the app imports (indented, one trailing newline)."""
    return json.dumps(json.loads(dlo_layout(rig, task).to_json()), indent=2, ensure_ascii=False) + "\n"
