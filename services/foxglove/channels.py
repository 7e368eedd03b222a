"""The bus as Foxglove channels: every dlo key as a JSON channel with its message's JSON Schema, and the derived
3D scene (the shape against the goal) on dlo/<rig>/foxglove/scene. One feed for both sinks: the live bridge's
WebSocket server and an MCAP file (`dlo foxglove convert`).

    feed = FoxgloveFeed(foxglove.Context())
    feed.log("dlo/sim/features/twin", payload_bytes, log_time_ns)
"""

from __future__ import annotations

import json

import foxglove
from foxglove.channels import SceneUpdateChannel

from schemas.export import json_schema_bytes
from schemas.keys import GOAL, GOAL_RESPONSE, ROBOT_STATE, features_key, message_for_key
from services.foxglove.scene import shape_scene

SCENE_SUFFIX = "foxglove/scene"


def rig_of(key: str) -> str | None:
    parts = key.split("/", 2)
    return parts[1] if len(parts) == 3 and parts[0] == "dlo" else None


def suffix_of(key: str) -> str:
    return key.split("/", 2)[2] if rig_of(key) else key


class FoxgloveFeed:
    """Bus payloads in, Foxglove channels out (created on first use). Not thread-safe: one caller at a time."""

    def __init__(self, context: foxglove.Context, features: str = "twin"):
        self.context = context
        self.features_suffix = features_key(features).suffix
        self._channels: dict[str, foxglove.Channel] = {}
        self._scenes: dict[str, SceneUpdateChannel] = {}
        self._goal: dict[str, dict] = {}     # rig → the newest goal shape (accepted ones stay drawn)
        self._ends: dict[str, list] = {}     # rig → the newest end positions
        self.logged = 0

    def _channel(self, key: str) -> foxglove.Channel | None:
        channel = self._channels.get(key)
        if channel is None:
            model = message_for_key(key)
            if model is None:
                return None
            schema = foxglove.Schema(name=model.schema_id(), encoding="jsonschema", data=json_schema_bytes(model))
            channel = self._channels[key] = foxglove.Channel(key, schema=schema, message_encoding="json",
                                                             context=self.context)
        return channel

    def log(self, key: str, payload: bytes, log_time_ns: int) -> None:
        """One bus payload: onto its key's channel (keys without a message are left out), and into the scene."""
        channel = self._channel(key)
        if channel is None:
            return
        channel.log(payload, log_time=log_time_ns)
        self.logged += 1
        rig, suffix = rig_of(key), suffix_of(key)
        if suffix not in (GOAL.suffix, GOAL_RESPONSE.suffix, ROBOT_STATE.suffix, self.features_suffix):
            return
        try:
            msg = json.loads(payload)
        except ValueError:
            return
        if suffix == GOAL.suffix:
            self._goal[rig] = msg
        elif suffix == GOAL_RESPONSE.suffix and not msg.get("accepted", True) \
                and self._goal.get(rig, {}).get("goal_id") == msg.get("goal_id"):
            self._goal.pop(rig, None)  # a rejected goal is not drawn
        elif suffix == ROBOT_STATE.suffix:
            self._ends[rig] = msg.get("ends_pos")
        elif msg.get("valid", True) and msg.get("positions"):
            goal = self._goal.get(rig) or {}
            try:
                scene = shape_scene(log_time_ns, msg["positions"], self._ends.get(rig), goal.get("positions"),
                                    goal.get("targets"))
            except (ValueError, TypeError, IndexError):
                return
            self._scene(rig).log(scene, log_time=log_time_ns)

    def _scene(self, rig: str) -> SceneUpdateChannel:
        if rig not in self._scenes:
            self._scenes[rig] = SceneUpdateChannel(f"dlo/{rig}/{SCENE_SUFFIX}", context=self.context)
        return self._scenes[rig]

