"""The message models: validation (finite numbers, consistent shapes, bounded sizes), keys, JSON Schema export."""

from __future__ import annotations

import json
import math
import subprocess

import pytest
from pydantic import ValidationError

from conftest import dlo_process
from schemas import messages as m
from schemas.examples import concrete_suffix, example
from schemas.export import export_schemas, json_schema_bytes
from schemas.keys import ALL_KEYS, HEALTH, ROBOT_STATE, alive_key, health_key, message_for_key


@pytest.mark.parametrize("model", m.ALL_MESSAGES, ids=lambda model: model.__name__)
def test_every_example_is_valid_and_survives_json(model):
    msg = example(model, 3)
    assert msg.kind == model.schema_id() and model.schema_id().startswith(f"dlo.{model.__name__}/v")
    assert model.from_json_bytes(msg.to_json_bytes()) == msg


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_numbers_are_rejected(bad):
    with pytest.raises(ValidationError):
        m.FeaturePositions(source="twin", seq=0, positions=[[0.0, bad]])
    with pytest.raises(ValidationError):
        m.VelocityCommand(task="2d", seq=0, r_dot=[0.0, 0.0, bad, 0.0, 0.0, 0.0])
    with pytest.raises(ValidationError):
        m.GoalOutcome(goal_id="g", success=False, final_error_m=bad)


def test_nan_in_json_is_rejected():
    good = example(m.VelocityCommand).to_json_bytes()
    for token in (b"NaN", b"Infinity", b"1e999"):
        with pytest.raises(ValidationError):
            m.VelocityCommand.model_validate_json(good.replace(b'"r_dot":[0.0', b'"r_dot":[' + token))


@pytest.mark.parametrize("build, why", [
    (lambda: m.FeaturePositions(source="twin", seq=0, positions=[[0.0, 0.0], [1.0, 2.0, 3.0]]), "different lengths"),
    (lambda: m.FeaturePositions(source="vision", seq=0, positions=[[0.0, 0.0]], confidence=[0.5, 0.5]), "confidence"),
    (lambda: m.VelocityCommand(task="2d", seq=0, r_dot=[0.0] * 3), "task 2d has n = 6"),
    (lambda: m.EndEffectorState(task="real2d", seq=0, ends_pos=[[0.0] * 3] * 2, ends_quat=[[0, 0, 0, 1]] * 2,
                                r_dot_applied=[0.0] * 6), "n = 3"),
    (lambda: m.GoalShape(goal_id="g", positions=[[0.0, 0.0]] * 3, targets=[0, 1]), "2 target indices"),
    (lambda: m.GoalShape(goal_id="g", positions=[[0.0, 0.0]] * 2, targets=[1, 1]), "repeat"),
    (lambda: m.JacobianRequest.model_validate(example(m.JacobianRequest).model_dump() | {"task": "3d"}), "l = 3"),
    (lambda: m.JacobianRequest.model_validate(example(m.JacobianRequest).model_dump() | {"targets": [0, 8]}),
     "out of range"),
    (lambda: m.JacobianReply(jacobian=[[0.0] * 6, [0.0] * 5]), "different lengths"),
    (lambda: m.CameraFrame.model_validate(example(m.CameraFrame).model_dump() | {"intrinsics": [[1.0, 0, 0]] * 2}),
     "at least 3"),
])
def test_inconsistent_shapes_are_rejected(build, why):
    with pytest.raises(ValidationError, match=why):
        build()


def test_sizes_are_bounded_and_unknown_fields_refused():
    with pytest.raises(ValidationError):
        m.FeaturePositions(source="twin", seq=0, positions=[[0.0, 0.0]] * 65)
    with pytest.raises(ValidationError):
        m.GoalResponse(goal_id="g", accepted=False, reason="x" * 1001)
    with pytest.raises(ValidationError, match="Extra inputs"):
        m.GoalCancel.model_validate({"goal_id": "g", "colour": "red"})
    with pytest.raises(ValidationError):  # a message of another kind is not this one
        m.GoalCancel.model_validate_json(example(m.GoalResponse).to_json_bytes())


def test_every_key_lives_under_the_rig_and_maps_back_to_its_message():
    for key in ALL_KEYS:
        assert key.message in m.ALL_MESSAGES
        concrete = f"dlo/lab/{concrete_suffix(key)}"
        assert key.on("lab").startswith("dlo/lab/")
        assert message_for_key(concrete) is key.message, concrete
    assert len({k.suffix for k in ALL_KEYS}) == len(ALL_KEYS)
    assert message_for_key(health_key("controller", "lab")) is HEALTH.message
    assert message_for_key("dlo/lab/health/a/b") is None
    assert message_for_key(alive_key("controller")) is None
    assert message_for_key("other/sim/robot/state") is None and message_for_key("dlo") is None
    assert message_for_key(ROBOT_STATE.on()) is m.EndEffectorState


def test_export_writes_one_json_schema_per_model(tmp_path):
    written = export_schemas(tmp_path / "a")
    assert sorted(p.name for p in written) == sorted(f"{model.__name__}.schema.json" for model in m.ALL_MESSAGES)
    for path, model in zip(written, m.ALL_MESSAGES):
        schema = json.loads(path.read_text())
        assert schema["type"] == "object" and schema["$id"] == model.schema_id()  # what Foxglove needs
        assert path.read_bytes() == json_schema_bytes(model)
    proc = dlo_process("schemas", "export", str(tmp_path / "b"), stdout=subprocess.PIPE, text=True)
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0
    assert len(out.split()) == len(m.ALL_MESSAGES) == len(list((tmp_path / "b").glob("*.schema.json")))


def test_descriptions_carry_units_for_physical_fields():
    """Every float field of a message says its unit (or that it has none) in its description."""
    units = ("m", "s", "rad", "pixels", "ns", "[0, 1]")
    for model in m.ALL_MESSAGES:
        for name, field in model.model_fields.items():
            if name.endswith(("_m", "_s", "_ns")) or name in ("positions", "r_dot", "ends_pos"):
                assert field.description and any(u in field.description for u in units), f"{model.__name__}.{name}"
