"""The `dlo` command. Thin: each subcommand lives beside its service and is imported only when used."""

from __future__ import annotations

import importlib
import importlib.util

import click

# name → "module:attribute" of a click command or group
COMMANDS: dict[str, str] = {
    "router": "services.bus.router:router",
    "credentials": "services.bus.credentials_cli:credentials",
    "record": "services.recorder.cli:record",
    "replay": "services.replay.cli:replay",
    "foxglove": "services.foxglove.cli:foxglove",
    "schemas": "services.schemas_cli:schemas",
    "robot-io": "services.robot_io.cli:robot_io",
    "goals": "services.robot_io.cli:goals",
    "collect": "services.robot_io.cli:collect",
    "robot": "services.robot_io.ur5.cli:robot",
    "ur-sim": "services.ur_sim.cli:ur_sim",
    "train": "services.estimator.cli:train",
    "train-fkm": "services.estimator.cli:train_fkm",
    "train-sac": "services.experiment.cli:train_sac_command",
    "model": "services.estimator.cli:model",
    "models": "services.estimator.cli:models",
    "estimator": "services.estimator.cli:estimator",
    "offline-eval": "services.estimator.cli:offline_eval",
    "controller": "services.controller.cli:controller",
    "goal": "services.controller.cli:goal",
    "status": "services.controller.cli:status",
    "up": "services.launcher.cli:up",
    "down": "services.launcher.cli:down",
    "demo": "services.launcher.cli:demo",
    "eval": "services.experiment.cli:eval_command",
    "report": "services.experiment.cli:report_command",
    "sweep": "services.experiment.sweep_cli:sweep",
    "physics-gap": "services.experiment.physics_gap_cli:physics_gap",
    "vision": "services.vision.cli:vision",
    "calibrate": "services.vision.cli:calibrate",
}


def _available(target: str) -> bool:
    module = target.split(":")[0]
    try:
        return importlib.util.find_spec(module) is not None
    except ModuleNotFoundError:
        return False


class LazyGroup(click.Group):
    def list_commands(self, ctx):
        return sorted(name for name, target in COMMANDS.items() if _available(target))

    def get_command(self, ctx, name):
        target = COMMANDS.get(name)
        if target is None or not _available(target):
            return None
        module, attr = target.split(":")
        return getattr(importlib.import_module(module), attr)


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.version_option(package_name="dlo")
def main():
    """Shape control of deformable linear objects (Yu, Zhong, Li, ICRA 2022) over a Zenoh bus.

    \b
    Start a whole stack on the PyBullet twin and send it a goal:
      dlo up --task 2d                       router, robot_io, estimator, controller, recorder
      dlo goals make --task 2d --dlo test --count 5 --out goals.json
      dlo goal send goals.json --index 0 && dlo goal wait
      dlo down

    Every service takes --connect ENDPOINT (default: $DLO_CONNECT, then tcp/127.0.0.1:7447) and
    --rig NAME (the dlo/<rig>/... namespace, default sim). `dlo COMMAND --help` explains each command.
    """


if __name__ == "__main__":
    main()
