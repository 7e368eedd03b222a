"""`dlo vision` (the service and `dlo vision check`) and `dlo calibrate`."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click
import numpy as np

from schemas.tasks import DEFAULT_FEATURES, TASKS
from services.flags import given_fields
from services.options import bus_options, check_twin_cameras


def _vector(text: str, n: int, what: str) -> np.ndarray:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != n:
        raise click.BadParameter(f"{what} needs {n} comma-separated numbers, got {text!r}")
    return np.array(values)


def _ends(text: str | None) -> np.ndarray | None:
    if text is None:
        return None
    parts = text.split(";")
    if len(parts) not in (1, 2):
        raise click.BadParameter("--ends is 'x0,y0,z0' or 'x0,y0,z0;x1,y1,z1' (m)")
    return np.stack([_vector(p, 3, "--ends") for p in parts])


@click.group(invoke_without_command=True)
@click.option("--source", default="bus", show_default=True,
              help="bus (CameraFrame messages), device:N (a local camera) or file:PATH (an image, a folder or glob "
                   "of images, a video).")
@click.option("--calib", type=click.Path(exists=True, dir_okay=False, path_type=Path), default=None,
              help="calib.json from `dlo calibrate`; needed for device/file sources, overrides a bus frame's own camera.")
@click.option("--task", type=click.Choice(list(TASKS)), default="2d", show_default=True,
              help="2d/real2d: table-plane positions (x, y); 3d: x, y, z from the depth image.")
@click.option("--feature-count", "features", type=click.IntRange(1, 64), default=DEFAULT_FEATURES, show_default=True,
              help="m, the number of markers on the object.")
@click.option("--marker-radius-mm", type=click.FloatRange(min=0.5), default=None,
              help="radius of the spherical markers (default: what the frames say, else 11 mm).")
@click.option("--ends", default=None, help="fixed world positions of the grasped ends 'x0,y0,z0[;x1,y1,z1]' (m), "
                                           "when no robot state is on the bus.")
@click.option("--fps", type=click.FloatRange(min=0.1), default=10.0, show_default=True,
              help="device/file sources: frames per second to process.")
@click.option("--config", "config_path", type=click.Path(exists=True, dir_okay=False, path_type=Path), default=None,
              help="JSON with VisionConfig fields (detector colours, tracker margins); flags win.")
@click.option("--camera", "camera_name", default=None,
              help="which camera this one is: its calibration in a --calib file of several (from `dlo calibrate "
                   "--camera NAME`); on the bus, only that camera's frames (CameraFrame.camera) are taken.")
@click.option("--cameras", type=click.IntRange(1, 4), default=1, show_default=True,
              help="bus: fuse the frames of this many cameras of each instant (3d, robot-io --cameras 2: front and "
                   "side), each camera its own pipeline; with --calib, a file of several cameras, by name.")
@bus_options
@click.pass_context
def vision(ctx, source, calib, task, features, marker_radius_mm, ends, fps, config_path, camera_name, cameras,
           bus_config):
    """Feature positions from camera frames: detect the coloured markers (HSV segmentation, morphology,
    contours, sub-pixel moments), order them from grasped end 0 and keep that order from frame to frame,
    back-project them to the world (table plane in 2D, depth image in 3D) and publish them on
    dlo/<rig>/features/vision with per-feature confidence. A frame with a missing, merged or cut marker or
    an ambiguous order is published as valid=false with the reason, never as a guess.

    \b
    Examples:
      dlo vision --task 2d                                  frames from the twin (robot-io --camera)
      dlo vision --task 3d --cameras 2                      the twin's front and side views, fused
      dlo vision --source device:0 --calib calib.json       a USB camera over the table
      dlo vision --source 'file:frames/*.png' --calib calib.json --ends '0.3,0,0;0.8,0,0'
      dlo vision check --task 2d --dlo test --frames 50      accuracy against the twin's ground truth
    """
    if ctx.invoked_subcommand is not None:
        return
    from services.bus.lifecycle import setup_logging
    from services.vision.calibration import CameraSet, load_calibration
    from services.vision.pipeline import VisionConfig
    from services.vision.service import run
    from services.vision.sources import parse_source

    setup_logging()
    try:
        spec = parse_source(source)
    except ValueError as e:
        raise click.BadParameter(str(e), param_hint="--source") from None
    data = json.loads(config_path.read_text()) if config_path else {}
    data = {"task": task, "features": features, **data,
            **given_fields({"task": task, "features": features}, {"task": "task", "features": "features"})}
    if marker_radius_mm is not None:
        data["marker_radius_m"] = marker_radius_mm / 1000
    config = VisionConfig.model_validate(data)
    try:
        if cameras > 1 and camera_name:
            raise ValueError("--camera NAME takes one camera's frames; --cameras N fuses several: give one of them")
        if calib is None:
            calibration = None
        elif cameras > 1:
            calibration = CameraSet.load_named(calib)
        else:
            calibration = load_calibration(calib, camera_name)
        run(spec, bus_config, config, calibration, _ends(ends), fps, cameras, camera_name)
    except ValueError as e:
        raise click.ClickException(str(e)) from None


@vision.command("check")
@click.option("--task", type=click.Choice(["2d", "3d"]), default="2d", show_default=True)
@click.option("--dlo", "dlo_name", default="test", show_default=True, help="object: test, train-3, ... (see dlo collect)")
@click.option("--dlo-seed", type=int, default=None, help="a random object drawn with this seed instead")
@click.option("--frames", type=click.IntRange(1, 100_000), default=50, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True, help="motion, lighting and noise draws")
@click.option("--cameras", type=click.IntRange(1, 2), default=1, show_default=True,
              help="3d: 2 adds a second RGB-D view from above (CameraSetup.side_for_task), fused with the front one.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
def check(task, dlo_name, dlo_seed, frames, seed, cameras, quiet):
    """Render random shapes of the twin, run the detector on every frame (through the bus encoding) and
    print one JSON line: frames, valid_frames (frames that give every feature), mean/p95/max error (mm)
    against the ground truth (predicted features included), predicted features (hidden, cut, merged or out
    of view) and their error, ms_per_frame (detection + back-projection + ordering/tracking, summed over the
    views), render and codec ms, invalid reasons.

    \b
    Example:
      dlo vision check --task 3d --dlo-seed 4 --frames 100
      dlo vision check --task 3d --dlo-seed 9 --cameras 2
    """
    from services.vision.check import run_check

    check_twin_cameras(task, cameras)
    try:
        result = run_check(task, dlo_name, dlo_seed, frames, seed, progress=not quiet, cameras=cameras)
    except ValueError as e:
        raise click.ClickException(str(e)) from None
    click.echo(json.dumps(result))


def _board(text: str) -> tuple[int, int]:
    try:
        cols, rows = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise click.BadParameter(f"--board is COLSxROWS of inner corners, e.g. 9x6; got {text!r}") from None
    return cols, rows


@click.command()
@click.option("--images", default=None, help="chessboard views for the intrinsics: a folder or a glob of images.")
@click.option("--board", default="9x6", show_default=True, help="inner corners COLSxROWS")
@click.option("--square-mm", type=click.FloatRange(min=0.1), default=40.0, show_default=True, help="chessboard square side")
@click.option("--pose-image", type=click.Path(exists=True, dir_okay=False, path_type=Path), default=None,
              help="an image of a chessboard (same corners) lying flat on the table at --board-origin (camera pose); "
                   "a large one: a small board facing the camera leaves its tilt uncertain.")
@click.option("--pose-square-mm", type=click.FloatRange(min=0.1), default=None,
              help="square side of the board in --pose-image (default: --square-mm)")
@click.option("--board-origin", default="0,0,0", show_default=True,
              help="world position 'x,y,z' (m) of the board's first inner corner (next to its black corner square).")
@click.option("--board-yaw-deg", type=float, default=0.0, show_default=True,
              help="angle from world x to the board's rows (along which the first corners run).")
@click.option("--pose-points", type=click.Path(exists=True, dir_okay=False, path_type=Path), default=None,
              help="instead of --pose-image: JSON {\"world\": [[x, y, z], ...] (m), \"pixels\": [[u, v], ...]} "
                   "of at least 4 known table points.")
@click.option("--plane-z-mm", type=float, default=0.0, show_default=True,
              help="height of the marker centres above the world origin (table top + marker radius), for 2D.")
@click.option("--ideal-lens", is_flag=True, help="fit no distortion (a rendered or well-corrected camera)")
@click.option("--render-views", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="write rendered chessboard views of the twin's camera to this folder and exit (to try it out).")
@click.option("--twin-camera", type=click.Choice(["top", "front", "side"]), default="top", show_default=True,
              help="with --render-views: which of the twin's cameras (top: 2D; front and side: the two 3D views).")
@click.option("--camera", "camera_name", default=None,
              help="store the result as camera NAME in --out, beside the cameras already there (several cameras, "
                   "one file; `dlo vision --calib FILE --camera NAME` picks one). Default: a file of one camera.")
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), default=Path("calib.json"), show_default=True)
def calibrate(images, board, square_mm, pose_image, pose_square_mm, board_origin, board_yaw_deg, pose_points, plane_z_mm,
              ideal_lens, render_views, twin_camera, camera_name, out):
    """Camera intrinsics from chessboard views (cv2.calibrateCamera) and the camera pose in the table frame
    from known points on the table (cv2.solvePnP), written to calib.json for `dlo vision --calib`.

    \b
    Try it on rendered views of the twin's camera:
      dlo calibrate --render-views calib-views
      dlo calibrate --images 'calib-views/view-*.png' --board 9x6 --square-mm 40 --ideal-lens \\
          --pose-image calib-views/table.png --pose-square-mm 100 --board-origin=-0.4,-0.25,0 --plane-z-mm 4

    \b
    Several cameras, one file (the twin's two 3D views):
      dlo calibrate --render-views side-views --twin-camera side
      dlo calibrate --images 'side-views/view-*.png' --ideal-lens --pose-image side-views/table.png \\
          --pose-square-mm 100 --board-origin=-0.4,0.1,0 --camera side --out rig.json
      (the same for front), then: dlo vision --task 3d --calib rig.json --camera side ...
    """
    import cv2

    from services.vision.calibration import (Calibration, board_on_table, calibrate_intrinsics, load_points_file,
                                             pose_from_board, pose_from_points, save_camera)
    from services.vision.sources import image_files

    if render_views is not None:
        from services.vision.calib_views import (TABLE_BOARD_ORIGIN_3D_M, TABLE_BOARD_ORIGIN_M,
                                                 render_calibration_views, write_views)

        from services.robot_io.twin.render import CameraSetup

        setup = {"top": lambda: CameraSetup.for_task("2d", noise_std=1.0),
                 "front": lambda: CameraSetup.for_task("3d", noise_std=1.0, depth=False),
                 "side": lambda: CameraSetup.side_for_task("3d", noise_std=1.0, depth=False)}[twin_camera]()
        origin = TABLE_BOARD_ORIGIN_M if twin_camera == "top" else TABLE_BOARD_ORIGIN_3D_M
        truth = write_views(render_calibration_views(setup=setup, table_origin_m=origin), render_views)
        click.echo(f"wrote {render_views}/view-*.png, table.png (board origin {','.join(f'{v:g}' for v in origin)}) "
                   f"and truth.json (K = {np.round(truth['K'], 2).tolist()})")
        return
    if images is None or (pose_image is None) == (pose_points is None):
        raise click.UsageError("give --images and one of --pose-image / --pose-points (or --render-views DIR)")
    files = image_files(images) or []
    if not files:
        raise click.ClickException(f"no images at {images}")
    inner, square_m = _board(board), square_mm / 1000
    views = [cv2.imread(str(f), cv2.IMREAD_COLOR) for f in files]
    try:
        K, dist, rms, used = calibrate_intrinsics(views, inner, square_m, fix_distortion=ideal_lens)
        if pose_image is not None:
            img = cv2.imread(str(pose_image), cv2.IMREAD_COLOR)
            origin = _vector(board_origin, 3, "--board-origin")
            pose_square_m = (pose_square_mm or square_mm) / 1000
            pose, pose_rms = pose_from_board(img, inner, pose_square_m, board_on_table(origin, np.radians(board_yaw_deg)),
                                             K, dist)
        else:
            world, pixels = load_points_file(pose_points)
            pose, pose_rms = pose_from_points(world, pixels, K, dist)
    except ValueError as e:
        raise click.ClickException(str(e)) from None
    h, w = views[0].shape[:2]
    calib = Calibration(width=w, height=h, K=K.tolist(), distortion=dist.tolist(), world_from_camera=pose.tolist(),
                        plane_z_m=plane_z_mm / 1000, intrinsics_rms_px=rms, pose_rms_px=pose_rms, views_used=used)
    if camera_name:
        try:
            cameras = sorted(save_camera(out, camera_name, calib).cameras)
        except ValueError as e:
            raise click.ClickException(str(e)) from None
    else:
        calib.save(out)
        cameras = None
    click.echo(json.dumps({"out": str(out), **({"camera": camera_name, "cameras": cameras} if cameras else {}), "views_used": used, "of": len(views), "intrinsics_rms_px": round(rms, 3),
                           "pose_rms_px": round(pose_rms, 3), "fx": round(K[0, 0], 2), "fy": round(K[1, 1], 2),
                           "cx": round(K[0, 2], 2), "cy": round(K[1, 2], 2),
                           "camera_position_m": np.round(pose[:3, 3], 4).tolist()}))
    sys.stdout.flush()
