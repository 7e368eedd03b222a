"""Gymnasium environments of the twin (services/envs/shape_control.py), registered on import:

    import gymnasium
    env = gymnasium.make("services.envs:dlo/ShapeControl2D-v0")   # "module:id" imports this module first

Gymnasium 1.0 dropped the `gymnasium.envs` entry-point plugins that loaded third-party ids on
`import gymnasium`, so the ids exist once this package is imported (the "module:id" form does that).
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

ENV_IDS = {"2d": "dlo/ShapeControl2D-v0", "3d": "dlo/ShapeControl3D-v0", "real2d": "dlo/ShapeControlReal2D-v0"}

for _task, _id in ENV_IDS.items():
    if _id not in registry:
        register(id=_id, entry_point="services.envs.shape_control:ShapeControlEnv", kwargs={"task": _task})
