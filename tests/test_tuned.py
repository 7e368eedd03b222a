"""The reported settings (services/tuned.py) are what `dlo eval`, `dlo controller` and `dlo estimator` run
with by default, per task, and flags or config files still override them."""

from __future__ import annotations

import contextlib
import json
import logging

import pytest
from click.testing import CliRunner

import services.controller.cli as controller_cli
import services.controller.service as controller_service
import services.estimator.service as estimator_service
from services.estimator.cli import estimator
from services.experiment.config import EvalConfig
from services.tuned import merged


def test_merged_lays_nested_dicts_over_each_other():
    base = {"law": {"alpha": 0.3, "pinv_damping": 0.02}, "start": {"enabled": True}, "online_below_m": 0.1}
    assert merged(base, {"law": {"alpha": 1.0}, "online_below_m": None}) == {
        "law": {"alpha": 1.0, "pinv_damping": 0.02}, "start": {"enabled": True}, "online_below_m": None}
    assert base["law"]["alpha"] == 0.3  # not changed in place


@pytest.mark.parametrize("task, planar", [("2d", True), ("real2d", True), ("3d", False)])
def test_eval_defaults_are_the_reported_settings_of_the_task(task, planar):
    ours = EvalConfig.build(task, "ours")
    assert ours.controller.start.enabled is planar and ours.controller.refusals.enabled
    assert ours.controller.online_below_m == (0.1 if planar else None)
    assert ours.controller.law.pinv_damping == (0.0 if planar else 0.02)
    assert ours.online.enabled and ours.online.eta2 == (50.0 if planar else 200.0) and ours.online.max_step_gain == 0.1
    spatial = not planar  # the limits in the law and the far-goal approach are the 3D settings only
    assert ours.controller.twist.enabled is spatial and ours.controller.stretch.enabled is spatial
    assert (ours.controller.approach.first_above_m is not None) is spatial
    assert (ours.controller.stuck.min_time_left_s > 0) is spatial
    assert ours.controller.refusals.in_law is spatial
    offline = EvalConfig.build(task, "ours-offline", controller={"law": {"alpha": 0.5}})
    assert not offline.online.enabled and not offline.controller.online
    assert offline.controller.law.alpha == 0.5 and offline.controller.law.pinv_damping == ours.controller.law.pinv_damping


def test_a_summary_given_as_config_re_runs_as_it_ran_before_settings_added_since():
    from services.experiment.config import config_fields

    ran = json.loads(EvalConfig.build("3d", "ours").model_dump_json())
    del ran["controller"]["twist"], ran["controller"]["stretch"]   # as a summary made before they existed
    ran["controller"]["approach"].pop("first_above_m")
    summary = {"command": "dlo eval --task 3d ...", "parameters": ran}
    fields = config_fields(summary)
    assert fields.pop("task") == "3d" and fields.pop("method") == "ours"
    again = EvalConfig.build("3d", "ours", **fields)
    assert not again.controller.twist.enabled and not again.controller.stretch.enabled
    assert again.controller.approach.first_above_m is None
    assert again.controller.law == EvalConfig.build("3d", "ours").controller.law   # the recorded ones stay
    plain = {"controller": {"law": {"alpha": 0.5}}}                             # a plain config file: as it is
    assert config_fields(plain) == plain and EvalConfig.build("3d", "ours", **plain).controller.twist.enabled


def run_controller_cli(monkeypatch, *args) -> object:
    """The ControllerConfig `dlo controller ARGS` would serve with (nothing is started)."""
    seen = {}

    class Captured:
        def __init__(self, svc, config):
            seen["config"] = config

        def serve(self):
            pass

    @contextlib.contextmanager
    def no_bus(*_args, **_kw):
        yield type("Svc", (), {"announce": lambda self, settings=None: None, "log": logging.getLogger("test")})()

    monkeypatch.setattr(controller_service, "ControllerService", Captured)
    monkeypatch.setattr(controller_cli, "run_service", no_bus)
    monkeypatch.setattr(controller_cli, "setup_logging", lambda: None)
    result = CliRunner().invoke(controller_cli.controller, list(args), catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return seen["config"]


def test_the_controller_service_starts_with_the_task_settings_and_flags_win(monkeypatch, tmp_path):
    cfg_3d = run_controller_cli(monkeypatch, "--task", "3d")
    assert cfg_3d.law.pinv_damping == 0.02 and cfg_3d.online_below_m is None and cfg_3d.refusals.enabled
    cfg_2d = run_controller_cli(monkeypatch, "--task", "2d", "--no-start-phase")
    assert cfg_2d.online_below_m == 0.1 and cfg_2d.law.pinv_damping == 0.0 and not cfg_2d.start.enabled
    config = tmp_path / "c.json"
    config.write_text(json.dumps({"law": {"pinv_damping": 0.05}, "refusals": {"enabled": False}}))
    cfg_file = run_controller_cli(monkeypatch, "--task", "3d", "--config", str(config))
    assert cfg_file.law.pinv_damping == 0.05 and not cfg_file.refusals.enabled and cfg_file.online_below_m is None


def test_the_estimator_service_starts_with_the_task_settings_and_flags_win(monkeypatch):
    seen = []
    monkeypatch.setattr(estimator_service, "serve", lambda cfg, bus_config, realtime=None: seen.append(cfg.online))
    for args in (["--task", "3d"], ["--task", "2d"], ["--task", "3d", "--eta2", "60", "--max-step-gain", "inf"]):
        result = CliRunner().invoke(estimator, args, catch_exceptions=False)
        assert result.exit_code == 0, result.output
    assert [(o.eta2, o.max_step_gain) for o in seen] == [(200.0, 0.1), (50.0, 0.1), (60.0, float("inf"))]
