"""The Foxglove bridge, subscribed to as the app does (Foxglove WebSocket protocol), on a real bus; the layout."""

from __future__ import annotations

import json
import socket
import struct
import subprocess
import threading
import time

import pytest
import zenoh
from websockets.sync.client import connect

from conftest import ROOT, dlo_process, free_port, stop_process, wait_for_port
from schemas import keys
from schemas import messages as m

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]


def test_the_bridge_serves_bus_messages_and_the_scene_to_a_websocket_client(bus, router):
    port = free_port()
    proc = dlo_process("foxglove", "bridge", "--port", str(port), "--connect", router,
                       stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    stop = threading.Event()
    features = m.FeaturePositions(source="twin", seq=7, positions=[[0.0, 0.0], [0.1, 0.05], [0.2, 0.0]])
    goal = m.GoalShape(goal_id="g", positions=[[0.0, 0.1], [0.1, 0.15], [0.2, 0.1]])
    features_pub, goal_pub = bus.publisher(keys.FEATURES_TWIN), bus.publisher(keys.GOAL)

    def publish():  # until the test has what it waits for: the bridge makes a channel at a key's first message
        while not stop.wait(0.05):
            goal_pub.put(goal)
            features_pub.put(features)

    publisher = threading.Thread(target=publish)
    try:
        wait_for_port(port, timeout_s=30)
        publisher.start()
        channels, got = first_messages(port, {"dlo/sim/features/twin", "dlo/sim/foxglove/scene"})
    finally:
        stop.set()
        if publisher.is_alive():
            publisher.join()
        stop_process(proc)
    assert set(got) == {"dlo/sim/features/twin", "dlo/sim/foxglove/scene"}, (sorted(channels), sorted(got))
    assert channels["dlo/sim/features/twin"]["encoding"] == "json"
    assert channels["dlo/sim/features/twin"]["schemaName"] == "dlo.FeaturePositions/v1"
    assert m.FeaturePositions.model_validate_json(got["dlo/sim/features/twin"]) == features
    assert channels["dlo/sim/foxglove/scene"]["schemaName"] == "foxglove.SceneUpdate"
    scene = got["dlo/sim/foxglove/scene"]  # protobuf: the entity ids and the frame appear as strings
    assert b"shape" in scene and b"goal" in scene and b"world" in scene


def first_messages(port: int, wanted: set[str], timeout_s: float = 30) -> tuple[dict[str, dict], dict[str, bytes]]:
    """As the app does: the channels the bridge advertises, and the first message of each `wanted` topic."""
    with connect(f"ws://127.0.0.1:{port}", subprotocols=SUBPROTOCOLS, open_timeout=10) as ws:
        channels: dict[str, dict] = {}
        subscribed: dict[int, str] = {}
        got: dict[str, bytes] = {}
        deadline = time.monotonic() + timeout_s
        while set(got) != wanted and time.monotonic() < deadline:
            frame = ws.recv(timeout=max(0.1, deadline - time.monotonic()))
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg.get("op") == "advertise":
                    for ch in msg["channels"]:
                        channels[ch["topic"]] = ch
                        if ch["topic"] in wanted:
                            sub_id = len(subscribed) + 1
                            subscribed[sub_id] = ch["topic"]
                            subscribe(ws, sub_id, ch["id"])
                # the server may answer a subscription sent right after the advertisement with "Unknown
                # channel ID" (the app subscribes later, when a panel asks): subscribe again
                elif msg.get("op") == "status" and msg.get("message", "").startswith("Unknown channel ID: "):
                    channel_id = int(msg["message"].rsplit(" ", 1)[1])
                    topic = next(t for t, ch in channels.items() if ch["id"] == channel_id)
                    if topic in wanted:
                        subscribe(ws, next(i for i, t in subscribed.items() if t == topic), channel_id)
            elif frame[0] == 0x01:  # message data: opcode, subscription id, log time, payload
                sub_id, _log_time = struct.unpack_from("<IQ", frame, 1)
                got.setdefault(subscribed[sub_id], frame[13:])
    return channels, got


def own_address() -> str | None:
    """An address of this machine other than loopback, if it has one (no packet is sent)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.connect(("10.255.255.255", 1))
            address = s.getsockname()[0]
        except OSError:
            return None
    return None if address.startswith("127.") else address


def test_on_a_secure_stack_the_bridge_joins_as_the_viewer_and_listens_on_loopback(tmp_path, monkeypatch):
    from secure_bus import secure_router
    from services.bus import Bus, BusConfig
    from services.bus.credentials import make_credentials
    from services.launcher.stack import default_run_dir

    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path))  # where `dlo up --secure` would keep a stack's state
    endpoint = f"tls/127.0.0.1:{free_port()}"
    credentials = default_run_dir(endpoint, "sim") / "credentials"
    make_credentials(credentials, endpoint, ["127.0.0.1"])
    port, stop = free_port(), threading.Event()
    features = m.FeaturePositions(source="twin", seq=3, positions=[[0.0, 0.0], [0.1, 0.0]])
    with secure_router(credentials, endpoint) as sec, \
            zenoh.open(BusConfig.from_file(sec.file("robot_io")).zenoh_config()) as session:
        proc = dlo_process("foxglove", "bridge", "--port", str(port), "--connect", endpoint,  # no --bus-config
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        bus = Bus(session, "sim")
        pub = bus.publisher(keys.FEATURES_TWIN)
        publisher = threading.Thread(target=lambda: [pub.put(features) for _ in iter(lambda: stop.wait(0.05), True)])
        try:
            wait_for_port(port, timeout_s=30)
            publisher.start()
            _, got = first_messages(port, {"dlo/sim/features/twin"})
            address = own_address()
            if address is not None:
                with socket.socket() as s, pytest.raises(OSError):
                    s.settimeout(2)
                    s.connect((address, port))  # only this machine reaches it
        finally:
            stop.set()
            if publisher.is_alive():
                publisher.join()
            bus.undeclare_all()
            stop_process(proc)
    assert m.FeaturePositions.model_validate_json(got["dlo/sim/features/twin"]) == features


def subscribe(ws, sub_id: int, channel_id: int) -> None:
    ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": sub_id, "channelId": channel_id}]}))


def test_the_shipped_layout_is_the_generated_one_and_names_the_stack_topics():
    from services.foxglove.layout import layout_json

    shipped = (ROOT / "deploy" / "foxglove" / "dlo-layout.json").read_text()
    assert shipped == layout_json("sim", "2d")  # regenerate: dlo foxglove layout --out deploy/foxglove/dlo-layout.json
    text = json.dumps(json.loads(shipped))
    assert "dlo/sim/foxglove/scene" in text and "ThreeDee" in text
    for key in (keys.CONTROLLER_STATUS, keys.ROBOT_COMMAND):
        assert f'\\"{key.on()}\\"' in text
    lab = json.loads(layout_json("lab", "3d"))
    assert "dlo/lab/foxglove/scene" in json.dumps(lab) and "dlo/sim/" not in json.dumps(lab)
