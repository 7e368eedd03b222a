"""One rule for settings: a --config file, then the flags that were given; a flag not given never overrides
the file (nor the task's reported settings, services/tuned.py)."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from services.cli import main


@pytest.fixture
def captured(monkeypatch):
    """What the service commands would serve with, instead of serving."""
    import services.controller.cli as controller_cli
    import services.estimator.service as estimator_service
    import services.vision.service as vision_service

    seen: dict = {}
    monkeypatch.setattr(controller_cli, "serve", lambda config, *a, **k: seen.setdefault("controller", config))
    monkeypatch.setattr(estimator_service, "serve", lambda cfg, *a, **k: seen.setdefault("estimator", cfg))
    monkeypatch.setattr(vision_service, "run", lambda spec, bus, config, *a, **k: seen.setdefault("vision", config))
    return seen


def invoke(*args):
    result = CliRunner().invoke(main, list(args), catch_exceptions=False)
    assert result.exit_code == 0, result.output


FILE = {"task": "3d", "clock": "sim", "stop_when": "budget", "online": False, "features_source": "vision",
        "law": {"alpha": 0.7, "max_linear_m_s": 0.05, "max_angular_rad_s": 0.2}}


def test_the_controller_keeps_every_setting_of_its_config_file(tmp_path, captured):
    path = tmp_path / "controller.json"
    path.write_text(json.dumps(FILE))
    invoke("controller", "--config", str(path))
    c = captured["controller"]
    assert (c.task, c.clock, c.stop_when, c.online, c.features_source) == ("3d", "sim", "budget", False, "vision")
    assert (c.law.alpha, c.law.max_linear_m_s, c.law.max_angular_rad_s) == (0.7, 0.05, 0.2)
    assert c.law.pinv_damping == 0.02  # the file's task picks the reported settings it is laid over (3d)


def test_the_controllers_given_flags_win_over_the_file(tmp_path, captured):
    path = tmp_path / "controller.json"
    path.write_text(json.dumps(FILE))
    invoke("controller", "--config", str(path), "--alpha", "0.9", "--clock", "wall", "--task", "2d")
    c = captured["controller"]
    assert (c.task, c.clock, c.law.alpha) == ("2d", "wall", 0.9)
    assert (c.stop_when, c.online, c.law.max_linear_m_s, c.law.max_angular_rad_s) == ("budget", False, 0.05, 0.2)
    assert c.law.pinv_damping == 0.0  # --task 2d: the planar reported settings


def test_the_controller_without_a_file_keeps_its_defaults(captured):
    invoke("controller")
    c = captured["controller"]
    assert (c.task, c.clock, c.stop_when, c.online, c.law.alpha) == ("2d", "wall", "settled", True, 0.3)


def test_the_estimators_flags_not_given_keep_the_reported_rates(monkeypatch, captured):
    import services.tuned as tuned

    monkeypatch.setattr(tuned, "online_settings", lambda task: {"eta1": 5e-3, "eta2": 70.0, "hold_off_s": 1.0,
                                                               "max_step_gain": 0.2})
    invoke("estimator", "--task", "2d")
    o = captured.pop("estimator").online
    assert (o.enabled, o.eta1, o.eta2, o.hold_off_s, o.max_step_gain) == (True, 5e-3, 70.0, 1.0, 0.2)
    invoke("estimator", "--task", "2d", "--eta1", "0.01", "--offline")
    o = captured["estimator"].online
    assert (o.enabled, o.eta1, o.eta2, o.hold_off_s) == (False, 0.01, 70.0, 1.0)


def test_vision_keeps_the_files_task_and_feature_count(tmp_path, captured):
    path = tmp_path / "vision.json"
    path.write_text(json.dumps({"task": "3d", "features": 6}))
    invoke("vision", "--config", str(path))
    v = captured.pop("vision")
    assert (v.task, v.features) == ("3d", 6)
    invoke("vision", "--config", str(path), "--feature-count", "5")
    assert (captured["vision"].task, captured["vision"].features) == ("3d", 5)
