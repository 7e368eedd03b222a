"""What an evaluation run is: the task, the method and every parameter of the method, in one model."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, Field

from schemas.paper import TIME_BUDGET_S, TOLERANCE_M
from schemas.tasks import TaskName
from services.controller.config import ControllerConfig
from services.baselines.mppi import MPPIConfig
from services.estimator.adaptive import OnlineConfig
from services.core.choices import FeatureSource, PhysicsName
from services.core.pose_servo import PoseServo
from services.experiment.realism import Realism
from services.experiment.vision_loop import VisionLoopConfig
from services.baselines.wls import WLSConfig
from services.tuned import controller_settings, merged, online_settings

Method = Literal["ours", "ours-offline", "wls", "fkm-mpc", "sac", "replay"]
METHODS: tuple[str, ...] = ("ours", "ours-offline", "wls", "fkm-mpc", "sac", "replay")
METHOD_LABELS = {"ours": "Ours", "ours-offline": "Ours (w/o online)", "wls": "WLS", "fkm-mpc": "FKM+MPC", "sac": "SAC",
                 "replay": "Replay (end poses)"}
END_TO_END = ("fkm-mpc", "sac")
"""Methods whose command comes straight from their own controller (services/baselines: fkm_mpc.py, sac.py)."""


class EvalConfig(BaseModel):
    """One method on one task. `controller` and `online` are the very configs the services take."""

    task: TaskName
    method: Method
    model_path: Path | None = Field(None, description="the method's learned model: RBFN checkpoint (ours, ours-offline), "
                                                      "biLSTM forward model (fkm-mpc), SAC policy (sac); None: the shipped one")
    controller: ControllerConfig = Field(description="control law, start phase, period (the controller service's config)")
    online: OnlineConfig = Field(description="online update law (the estimator's config); disabled for ours-offline")
    wls: WLSConfig = Field(default_factory=WLSConfig)
    replay: PoseServo = Field(default_factory=PoseServo, description="replay: the end pose servo toward the goal's recorded end poses")
    mpc: MPPIConfig = Field(default_factory=MPPIConfig, description="fkm-mpc: the sampling MPC on the forward model")
    physics: PhysicsName | None = Field(None, description="the twin's engine (services/robot_io/physics.py); "
                                                         "None: the goals file's")
    features: FeatureSource = Field("twin", description="what the controller sees: the twin's ground "
                                                                 "truth, or its camera through dlo vision's pipeline")
    vision: VisionLoopConfig = Field(default_factory=VisionLoopConfig, description="features=vision: camera and pipeline")
    tolerance_m: float = Field(TOLERANCE_M, gt=0, description="success: final task error under this, m (the paper: 5 cm)")
    time_budget_s: float = Field(TIME_BUDGET_S, gt=0, description="control time per case, s of sim time (the paper: 30 s)")
    realism: Realism = Field(default_factory=Realism, description="feature noise and actuation delay (none by default)")

    @classmethod
    def build(cls, task: str, method: str, start_phase: bool | None = None, **fields) -> "EvalConfig":
        """The defaults of `method` on `task`: sim clock, the whole budget, the reported settings of the task
        (services/tuned.py: start phase, refused steps, damping, online update law), online updates for
        `ours` only. `fields` override (nested dicts are merged into the defaults)."""
        controller = merged(controller_settings(task), {"task": task, "clock": "sim", "stop_when": "budget",
                                                         "online": method == "ours"})
        if start_phase is not None:
            controller["start"]["enabled"] = start_phase
        online = merged(online_settings(task), {"enabled": method == "ours"})
        controller = merged(controller, fields.pop("controller", None) or {})
        online = merged(online, fields.pop("online", None) or {})
        return cls(task=task, method=method, controller=ControllerConfig(**controller),
                   online=OnlineConfig(**online), **fields)

    @property
    def uses_model(self) -> bool:
        return self.method in ("ours", "ours-offline")


def config_fields(data: dict) -> dict:
    """The EvalConfig fields a `dlo eval --config` file gives: the file's own, or, for a run's summary.json,
    the very settings it ran with, where a setting added since takes its model default (the behaviour before
    it existed), never today's reported value."""
    if "parameters" in data and "command" in data:
        return json.loads(EvalConfig.model_validate(data["parameters"]).model_dump_json())
    return data
