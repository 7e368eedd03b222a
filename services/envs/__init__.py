"""Gymnasium environments of the twin (services/envs/shape_control.py), registered on `import gymnasium`:

    import gymnasium
    env = gymnasium.make("dlo/ShapeControl2D-v0")

pyproject.toml names `register_envs` in Gymnasium's plugin entry-point group `gymnasium.envs`, which
Gymnasium reads while it is imported (up to 0.29.1, the version pinned: 1.0 dropped the plugins).
Importing this package registers the ids as well (`gymnasium.make("services.envs:dlo/ShapeControl2D-v0")`).
It runs inside Gymnasium's own import, so it imports nothing but the registry, and only once it is called:
an `import services.envs` before Gymnasium's imports Gymnasium from there, which calls it through the plugin.
"""

from __future__ import annotations

ENV_IDS = {"2d": "dlo/ShapeControl2D-v0", "3d": "dlo/ShapeControl3D-v0", "real2d": "dlo/ShapeControlReal2D-v0"}


def register_envs() -> None:
    """Register the twin's ids (once: a second call, from the plugin and an import, changes nothing)."""
    from gymnasium.envs.registration import register, registry

    for task, env_id in ENV_IDS.items():
        if env_id not in registry:
            register(id=env_id, entry_point="services.envs.shape_control:ShapeControlEnv", kwargs={"task": task})


register_envs()
