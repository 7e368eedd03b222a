"""`dlo vision` as a process on a real router: twin frames in, ordered features out; bad frames answered."""

from __future__ import annotations

import base64
import subprocess
import time

import numpy as np
import pytest

from schemas import keys
from schemas.messages import EndEffectorState, FeaturePositions, ServiceHealth
from services.robot_io.twin.camera import TwinCamera, TwinCameraConfig
from tests.conftest import dlo_process, stop_process, wait_until
from tests.test_vision_twin import connected_twin, twin2d  # noqa: F401 - twin2d: the fixture


def answer_to(bus, box, publish, predicate, timeout_s=20.0) -> FeaturePositions:
    """Publish (again every 0.25 s, until the service has subscribed) until an answer satisfies `predicate`."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        publish()
        got = box.wait_for(predicate, 0.25)
        if got is not None:
            return got
    raise AssertionError("no answer from dlo vision")


def test_vision_service_publishes_ordered_features_and_answers_bad_frames(router, bus, twin2d):
    proc = dlo_process("vision", "--connect", router, "--task", "2d", stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        out = bus.latest(keys.FEATURES_VISION)
        camera = TwinCamera(twin2d)
        state_pub, frame_pub = bus.publisher(keys.ROBOT_STATE), bus.publisher(keys.CAMERA_FRAME)
        r_dot = np.array([0.03, 0.01, 0.2, -0.02, 0.0, -0.2])
        for step in range(3):
            twin2d.send_action(r_dot)
            s = twin2d.get_state()
            state = EndEffectorState(task="2d", seq=step, step=step, ends_pos=s.ends_pos.tolist(),
                                     ends_quat=s.ends_quat.tolist(), r_dot_applied=r_dot.tolist())
            frame = camera.frame_message(seq=step, step=step)

            def publish():
                state_pub.put(state)
                frame_pub.put(frame)

            # until the service's state subscription is live, a frame is answered "waiting for the position
            # of grasped end 0": a correct answer, but not the one this step is about
            got = answer_to(bus, out, publish,
                            lambda f, k=step: f.step == k and not (f.reason or "").startswith("waiting for the position"))
            assert got.source == "vision" and got.valid, got.reason
            assert np.abs(np.array(got.positions) - s.features).max() < 0.003
            assert len(got.confidence) == 8 and got.predicted == [False] * 8
            # stamped with the camera's capture time, carried from the frame, not the time vision published
            assert frame.capture_ns is not None and got.capture_ns == frame.capture_ns < got.stamp_ns

        broken = frame.model_copy(update={"data_b64": base64.b64encode(b"not an image").decode(), "step": 10})
        got = answer_to(bus, out, lambda: frame_pub.put(broken), lambda f: f.step == 10)
        assert not got.valid and "does not decode" in got.reason

        def garbage():
            bus.session.put(bus.key(keys.CAMERA_FRAME), b'{"kind": "dlo.CameraFrame/v1", "seq": -1}')

        got = answer_to(bus, out, garbage, lambda f: not f.valid and "rejected" in f.reason)
        assert got.positions == []
        assert proc.poll() is None, "a bad frame must not stop the service"
    finally:
        code = stop_process(proc)
        output = proc.stdout.read().decode(errors="replace")
    assert code == 0, output


@pytest.fixture
def twin3d():
    yield from connected_twin("3d")


@pytest.mark.slow
def test_vision_service_fuses_the_frames_of_two_cameras_of_each_instant(router, bus, twin3d):
    """`dlo vision --cameras 2`: the front and side frames of one instant, a pipeline each, fused; a camera whose
    frame is unusable or missing leaves the instant to the other one, and the health says so."""
    proc = dlo_process("vision", "--connect", router, "--task", "3d", "--cameras", "2",
                       stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        out = bus.latest(keys.FEATURES_VISION)
        health = bus.latest(keys.health_key("vision", bus.rig), model=ServiceHealth)
        camera = TwinCamera(twin3d, TwinCameraConfig().with_cameras("3d", 2))
        state_pub, frame_pub = bus.publisher(keys.ROBOT_STATE), bus.publisher(keys.CAMERA_FRAME)
        r_dot = np.array([0.02, 0.0, 0.01, 0.0, 0.1, 0.0, -0.02, 0.0, 0.0, 0.0, -0.1, 0.0])

        def step_answer(step, frames, fresh_capture=False):
            s = twin3d.get_state()
            state = EndEffectorState(task="3d", seq=step, step=step, ends_pos=s.ends_pos.tolist(),
                                     ends_quat=s.ends_quat.tolist(), r_dot_applied=r_dot.tolist())

            def publish():
                state_pub.put(state)
                for f in frames:
                    frame_pub.put(f.model_copy(update={"capture_ns": time.time_ns()}) if fresh_capture else f)

            got = answer_to(bus, out, publish,
                            lambda f: f.step == step and not (f.reason or "").startswith("waiting for the position"))
            assert got.valid, got.reason
            error_m = np.linalg.norm(np.array(got.positions) - s.features, axis=1)
            assert error_m.mean() < 0.005 and error_m.max() < 0.015, error_m
            return got

        for step in range(2):
            twin3d.send_action(r_dot)
            frames = camera.frame_messages(seq=step, step=step)
            assert [f.camera for f in frames] == ["front", "side"] and frames[0].capture_ns == frames[1].capture_ns
            got = step_answer(step, frames)
            assert got.capture_ns == frames[0].capture_ns and len(got.positions[0]) == 3

        twin3d.send_action(r_dot)
        front, side = camera.frame_messages(seq=2, step=2)
        broken = front.model_copy(update={"data_b64": base64.b64encode(b"not an image").decode()})
        step_answer(2, [broken, side])  # the side camera alone carries this instant
        # the side camera stops: after 0.5 s of front frames without it, the front one alone, and health says why
        twin3d.send_action(r_dot)
        step_answer(3, camera.frame_messages(seq=3, step=3)[:1], fresh_capture=True)
        assert health.wait_for(lambda h: h.state == "degraded" and "no frame of camera side" in h.detail, 5.0)
        assert proc.poll() is None
    finally:
        code = stop_process(proc)
        output = proc.stdout.read().decode(errors="replace")
    assert code == 0, output


def test_camera_publisher_sends_frames_of_the_state_at_its_rate(bus, twin2d):
    from services.robot_io.twin.camera_publisher import CameraPublisher

    frames = []
    bus.subscribe(keys.CAMERA_FRAME, frames.append)
    camera = CameraPublisher(twin2d, bus, rate_hz=5.0)  # every other 0.1 s step
    sent = []
    for step in range(5):
        sent.append(camera.after_state(step, twin2d.sim_time_s))
        twin2d.send_action(np.zeros(6))
    assert sent == [True, False, True, False, True]
    twin2d.reset()  # simulated time starts again: so do the frames
    assert camera.after_state(0, twin2d.sim_time_s)
    wait_until(lambda: len(frames) >= 4, 5)
    assert [f.step for f in frames] == [0, 2, 4, 0]
    assert frames[1].sim_time_s == pytest.approx(0.2) and frames[0].plane_z_m == pytest.approx(0.004)
    assert frames[0].encoding == "jpeg" and frames[0].width == 640 and frames[0].marker_radius_m == pytest.approx(0.011)


@pytest.mark.slow
def test_vision_reads_image_files_with_a_calibration(router, bus, tmp_path):
    import cv2

    from services.vision.calibration import Calibration
    from tests.test_vision_detect import PLANE_Z_M, arc_points, camera, draw_markers, ends_of

    cam = camera(distortion=(-0.1, 0.02, 0.0, 0.0, 0.0))
    rng = np.random.default_rng(0)
    shapes = [arc_points(bend_rad=b) for b in (0.6, 0.9, 1.2)]
    for i, pts in enumerate(shapes):
        cv2.imwrite(str(tmp_path / f"frame-{i}.png"), draw_markers(cam, pts, rng))
    Calibration(width=640, height=480, K=cam.K.tolist(), distortion=cam.distortion.tolist(),
                world_from_camera=cam.world_from_camera.tolist(), plane_z_m=PLANE_Z_M).save(tmp_path / "calib.json")
    ends = ends_of(shapes[0])
    got = []
    bus.subscribe(keys.FEATURES_VISION, got.append)
    proc = dlo_process("vision", "--connect", router, "--source", f"file:{tmp_path}", "--calib", str(tmp_path / "calib.json"),
                       "--ends", ";".join(",".join(str(v) for v in e) for e in ends), "--fps", "4",
                       "--marker-radius-mm", "11", stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        assert proc.wait(30) == 0, proc.stdout.read().decode(errors="replace")
    finally:
        stop_process(proc)
    wait_until(lambda: len(got) >= 3, 5)
    assert [m.valid for m in got] == [True] * 3, [m.reason for m in got]
    for msg, pts in zip(got, shapes):
        assert np.abs(np.array(msg.positions) - pts[:, :2]).max() < 0.001


@pytest.mark.slow
def test_vision_in_the_loop_with_robot_io_publishing_the_camera(router, bus):
    """robot-io --camera in lockstep: each command -> a state, twin features and a frame of the same step;
    dlo vision answers every frame with features of that step, matching the ground truth."""
    from schemas.messages import VelocityCommand

    twin_box, vision_box = bus.latest(keys.FEATURES_TWIN), bus.latest(keys.FEATURES_VISION)
    robot = dlo_process("robot-io", "--connect", router, "--task", "2d", "--clock", "sim", "--camera",
                        stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    vision = dlo_process("vision", "--connect", router, "--task", "2d", stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        # both idle-republish (robot_io its state and last frame every 0.5 s) until vision has answered step 0
        assert vision_box.wait_for(lambda f: f.step == 0 and f.valid, 30.0) is not None
        commands = bus.publisher(keys.ROBOT_COMMAND)
        assert commands.wait_matched(10), "robot_io never subscribed to commands"  # each command is put once
        for seq in range(1, 4):
            commands.put(VelocityCommand(task="2d", seq=seq, r_dot=[0.03, 0.0, 0.3, -0.02, 0.01, -0.2]))
            seen = vision_box.wait_for(lambda f, k=seq: f.step == k, 10.0)
            truth = twin_box.wait_for(lambda f, k=seq: f.step == k, 10.0)
            assert seen is not None and truth is not None and seen.valid, seen and seen.reason
            assert np.abs(np.array(seen.positions) - np.array(truth.positions)).max() < 0.003
    finally:
        codes = [stop_process(p) for p in (vision, robot)]
        logs = [p.stdout.read().decode(errors="replace") for p in (vision, robot)]
    assert codes == [0, 0], logs
