"""Vision: marker detection and back-projection (pure), ordering along the object, calibration, the twin's
camera, and the `dlo vision` / `dlo calibrate` commands."""
