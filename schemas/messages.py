"""Every message that crosses the bus. JSON on the wire; units in each field's description."""

from __future__ import annotations

from typing import Annotated, Any, ClassVar, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from schemas.base import (MAX_DOF, MAX_FEATURES, MAX_INT64, ClockName, FeatureSource, Finite, Message, Point, Quat, Vec3,
                          same_shape)
from schemas.paper import CONTROL_PERIOD_S, TIME_BUDGET_S, TOLERANCE_M
from schemas.tasks import TaskName, task_spec

Positions = Annotated[list[Point], Field(max_length=MAX_FEATURES, description="rows of x, y[, z] in m, world frame")]
DofVector = Annotated[list[Finite], Field(max_length=MAX_DOF)]
Ends = Annotated[list[Vec3], Field(min_length=2, max_length=2, description="end 0 then end 1, x y z in m")]
EndQuats = Annotated[list[Quat], Field(min_length=2, max_length=2, description="end 0 then end 1, x y z w")]


class FeaturePositions(Message):
    """Positions of the m features along the object, from end 0 to end 1 (ground truth or vision)."""

    kind: Literal["dlo.FeaturePositions/v1"] = "dlo.FeaturePositions/v1"
    source: FeatureSource = Field(description="twin: simulator ground truth; vision: detected in a camera frame")
    seq: int = Field(ge=0, description="counter of the publisher")
    step: int | None = Field(None, ge=0, description="twin control step this sample belongs to (lockstep)")
    sim_time_s: Finite | None = Field(None, description="simulated time of the sample, s (twin only)")
    positions: Positions
    confidence: list[Annotated[float, Field(ge=0.0, le=1.0)]] | None = Field(
        None, max_length=MAX_FEATURES, description="per-feature confidence in [0, 1] (vision)")
    predicted: list[bool] | None = Field(
        None, max_length=MAX_FEATURES, description="per feature: true when it was not seen as a whole marker in this "
                                                   "frame (hidden, cut, merged, out of view) and comes from the "
                                                   "tracker's prediction (vision)")
    capture_ns: int | None = Field(None, ge=0, description="when the camera took the frame, ns since the Unix epoch "
                                                           "(stamp_ns is when this message was published)")
    valid: bool = Field(True, description="false: the features are not usable; `reason` says why")
    reason: str = Field("", max_length=500)

    @model_validator(mode="after")
    def _shapes(self):
        same_shape(self.positions)
        if self.confidence is not None and len(self.confidence) != len(self.positions):
            raise ValueError("confidence must have one entry per feature")
        if self.predicted is not None and len(self.predicted) != len(self.positions):
            raise ValueError("predicted must have one entry per feature")
        if self.valid and not self.positions:
            raise ValueError("a valid sample needs at least one feature")
        return self


class EndEffectorState(Message):
    """Poses of both grasped ends and the command robot_io actually applied in the last step."""

    kind: Literal["dlo.EndEffectorState/v1"] = "dlo.EndEffectorState/v1"
    task: TaskName
    seq: int = Field(ge=0)
    step: int | None = Field(None, ge=0, description="twin control step (lockstep)")
    sim_time_s: Finite | None = Field(None, description="simulated time, s (twin only)")
    ends_pos: Ends
    ends_quat: EndQuats
    r_dot_applied: DofVector = Field(description="velocity applied in the last step after safety clipping, m/s and rad/s per DoF")
    command_seq: int | None = Field(None, description="seq of the VelocityCommand that was applied, if any")
    measured_ns: int | None = Field(None, ge=0, description="when the poses were read from the robot, ns since the Unix "
                                                            "epoch (stamp_ns is when this message was published)")
    applied_ns: int | None = Field(None, ge=0, description="when robot_io began applying the command of command_seq "
                                                           "(the step that led to this state), ns since the Unix epoch")
    clipped: bool = Field(False, description="true when the safety layer changed the commanded velocity")
    clip_reasons: list[Annotated[str, Field(max_length=200)]] = Field(default_factory=list, max_length=16)
    fault: str = Field("", max_length=500, description="non-empty: the robot is stopped and latched until cleared")

    @model_validator(mode="after")
    def _shapes(self):
        n = task_spec(self.task).n
        if len(self.r_dot_applied) != n:
            raise ValueError(f"r_dot_applied has {len(self.r_dot_applied)} entries; task {self.task} has n = {n}")
        return self


class VelocityCommand(Message):
    """End-effector velocity ṙ for the next control step (eq. 13), ordered as the task's DoF."""

    kind: Literal["dlo.VelocityCommand/v1"] = "dlo.VelocityCommand/v1"
    task: TaskName
    seq: int = Field(ge=0, le=MAX_INT64)
    goal_id: str = Field("", max_length=100)
    r_dot: DofVector = Field(description="m/s for linear axes, rad/s for angular axes")
    duration_s: Annotated[float, Field(gt=0, le=1.0)] = Field(CONTROL_PERIOD_S, description="how long to apply it, s")
    computed_ns: int | None = Field(None, ge=0, le=MAX_INT64,
                                    description="when the controller computed it, ns since the Unix epoch")
    state_seq: int | None = Field(None, ge=0, description="seq of the EndEffectorState it was computed from (None: "
                                                          "a stop, computed from nothing)")
    features_seq: int | None = Field(None, ge=0, description="seq of the FeaturePositions it was computed from")

    @model_validator(mode="after")
    def _shapes(self):
        n = task_spec(self.task).n
        if len(self.r_dot) != n:
            raise ValueError(f"r_dot has {len(self.r_dot)} entries; task {self.task} has n = {n}")
        return self


class GoalShape(Message):
    """A desired shape: desired positions for the target features (the set C of eq. 13)."""

    kind: Literal["dlo.GoalShape/v1"] = "dlo.GoalShape/v1"
    goal_id: str = Field(min_length=1, max_length=100)
    targets: list[Annotated[int, Field(ge=0, lt=MAX_FEATURES)]] | None = Field(
        None, max_length=MAX_FEATURES, description="indices of the target features; default: all features in order")
    positions: Positions
    tolerance_m: Annotated[float, Field(gt=0, le=1.0)] = Field(TOLERANCE_M, description="success when the task error is below this, m")
    time_budget_s: Annotated[float, Field(gt=0, le=3600)] = Field(TIME_BUDGET_S, description="give up after this long, s")
    ends_pos: Ends | None = Field(None, description="end positions that produced this shape, if known (m)")
    ends_quat: EndQuats | None = None

    @model_validator(mode="after")
    def _shapes(self):
        same_shape(self.positions)
        if not self.positions:
            raise ValueError("a goal needs at least one desired position")
        if self.targets is not None:
            if len(self.targets) != len(self.positions):
                raise ValueError(f"{len(self.targets)} target indices but {len(self.positions)} desired positions")
            if len(set(self.targets)) != len(self.targets):
                raise ValueError("target indices repeat")
        return self


class GoalCancel(Message):
    kind: Literal["dlo.GoalCancel/v1"] = "dlo.GoalCancel/v1"
    goal_id: str = Field("", max_length=100, description="goal to cancel; empty: whatever runs")


class GoalResponse(Message):
    """The controller's answer to a goal: accepted, or rejected with a reason a person can act on."""

    kind: Literal["dlo.GoalResponse/v1"] = "dlo.GoalResponse/v1"
    goal_id: str = Field(max_length=100)
    accepted: bool
    reason: str = Field("", max_length=1000)
    features_m: int | None = Field(None, ge=1, le=MAX_FEATURES,
                                   description="accepted: the number of features the goal was validated against")
    length_m: Finite | None = Field(None, description="accepted: the object length the goal was validated against, m "
                                                      "(None: unknown)")
    robot_limits: dict[str, Any] | None = Field(
        None, description="accepted: the limits robot_io announced (its safety layer's), which the goal's workspace "
                          "and speeds were held within (None: none announced)")


class GoalOutcome(Message):
    kind: Literal["dlo.GoalOutcome/v1"] = "dlo.GoalOutcome/v1"
    goal_id: str = Field(max_length=100)
    success: bool
    final_error_m: Finite | None = Field(None, description="task error when the goal ended, m")
    task_time_s: Finite | None = Field(None, description="time until the error first fell under the tolerance, s")
    elapsed_s: Finite = Field(0.0, description="time from acceptance to the end, s")
    reason: str = Field("", max_length=1000)
    result: Literal["succeeded", "failed", "preempted", "cancelled"] | None = Field(
        None, description="how it ended: preempted by a newer goal, cancelled by an operator (or a robot home/reset)")
    stage: str = Field("", max_length=20, description="the stage it ended in (crossing, approach, start, tracking, recovering)")
    recoveries: int = Field(0, ge=0, description="how often the controller tried to recover from a stuck error")


class Transition(Message):
    """What happened over the last step, for the online update (eq. 14)."""

    kind: Literal["dlo.Transition/v1"] = "dlo.Transition/v1"
    x_dot: Positions = Field(description="measured feature velocities, m/s, all m features")
    r_dot: DofVector = Field(description="applied end velocity, m/s and rad/s")
    dt_s: Annotated[float, Field(gt=0, le=10)] = Field(CONTROL_PERIOD_S, description="duration of the step, s")

    @model_validator(mode="after")
    def _shapes(self):
        same_shape(self.x_dot)
        return self


class JacobianRequest(Message):
    """Ask the estimator for Ĵ at the current state; optionally teach it the last transition."""

    kind: Literal["dlo.JacobianRequest/v1"] = "dlo.JacobianRequest/v1"
    task: TaskName
    goal_id: str = Field("", max_length=100, description="a new goal id resets the online weights (if so configured)")
    positions: Positions = Field(description="current positions of all m features, m")
    ends_pos: Ends
    ends_quat: EndQuats
    targets: list[Annotated[int, Field(ge=0, lt=MAX_FEATURES)]] = Field(max_length=MAX_FEATURES)
    task_error: Positions | None = Field(None, description="Δx of the targets, current minus desired, m")
    transition: Transition | None = None
    online: bool = Field(True, description="apply the online update law with this request's transition")
    tick: int | None = Field(None, ge=0, description="the controller tick that asks (its ControllerStatus.tick), for "
                                                     "the record")

    @model_validator(mode="after")
    def _shapes(self):
        spec = task_spec(self.task)
        w = same_shape(self.positions)
        if self.positions and w != spec.l:
            raise ValueError(f"positions have {w} coordinates; task {self.task} has l = {spec.l}")
        m = len(self.positions)
        if any(t >= m for t in self.targets):
            raise ValueError(f"target index out of range for {m} features")
        if self.task_error is not None and len(self.task_error) != len(self.targets):
            raise ValueError("task_error needs one row per target")
        if self.transition is not None:
            if len(self.transition.x_dot) != m or len(self.transition.r_dot) != spec.n:
                raise ValueError(f"transition must have x_dot of {m} rows and r_dot of {spec.n}")
        return self

    def asks_same(self, other: JacobianRequest) -> bool:
        """The same question as `other`: every field equal but the publish times (its transition's too)."""
        return _unstamped(self) == _unstamped(other)


def _unstamped(message: Message) -> dict:
    fields = {k: v for k, v in message.__dict__.items() if k != "stamp_ns"}
    return {k: _unstamped(v) if isinstance(v, Message) else v for k, v in fields.items()}


class JacobianReply(Message):
    kind: Literal["dlo.JacobianReply/v1"] = "dlo.JacobianReply/v1"
    ok: bool = True
    error: str = Field("", max_length=1000, description="why the request was refused (ok = false)")
    targets: list[int] = Field(default_factory=list, max_length=MAX_FEATURES)
    jacobian: list[DofVector] = Field(default_factory=list, max_length=MAX_FEATURES * 3,
                                      description="Ĵ^c, |C|·l rows by n columns; (m/s) per (m/s or rad/s)")
    model_version: str = Field("", max_length=200)
    update_count: int = Field(0, ge=0, description="online updates applied since the last reset")
    updated: bool = Field(False, description="this request's transition changed the weights (eq. 14)")
    update_skipped: str = Field("", max_length=500, description="why this request's transition was not learned from")
    reset: bool = Field(False, description="the weights went back to the offline model before this reply (new goal)")
    tick: int | None = Field(None, ge=0, description="the request's tick, echoed")
    compute_ms: Finite | None = Field(None, ge=0, description="how long the estimator worked on the request "
                                                               "(JacobianServer.handle: the online update and Ĵ, a "
                                                               "wait for its rehearsal included), ms; None: not "
                                                               "measured")

    @model_validator(mode="after")
    def _shapes(self):
        same_shape(self.jacobian)
        return self


class TickSample(BaseModel):
    """What a controller tick acted on (services/core/sample.Sample, but the command): the next tick's transition
    starts from it."""

    model_config = ConfigDict(extra="forbid")

    positions: Positions = Field(description="all m features, m")
    ends_pos: Ends
    ends_quat: EndQuats
    r_dot_applied: DofVector = Field(description="the velocity applied during the step that led to it")
    time_s: Finite = Field(description="when the features were taken (wall: capture time; sim: sim time), s")
    step: int | None = Field(None, ge=0, description="twin step of the features, if known")
    state_step: int | None = Field(None, ge=0, description="twin step of the robot state, if known")


class JacobianContext(Message):
    """What the controller's next tick will ask the estimator besides the new state and features, put after every
    tick: with it the estimator builds that request itself the moment the state arrives and pushes Ĵ
    (JacobianPush); and which pushed answer the tick just used, so the estimator applies its online update."""

    kind: Literal["dlo.JacobianContext/v1"] = "dlo.JacobianContext/v1"
    seq: int = Field(ge=0, le=MAX_INT64, description="counts the contexts the controller put")
    task: TaskName
    goal_id: str = Field("", max_length=100, description="the running goal; empty: none runs (nothing to push)")
    targets: list[Annotated[int, Field(ge=0, lt=MAX_FEATURES)]] = Field(default_factory=list, max_length=MAX_FEATURES)
    desired: Positions = Field(default_factory=list, description="the goal's positions of the targets, in their order, m")
    prev: TickSample | None = Field(None, description="where the next transition starts (None: no transition: a gap)")
    online: bool = Field(True, description="the controller asks for the online update (ControllerConfig.online)")
    online_below_m: Finite | None = Field(None, gt=0, description="... only while the task error is under this, m")
    period_s: Finite = Field(CONTROL_PERIOD_S, gt=0, description="the control period, s")
    clock: ClockName = "wall"
    features_source: FeatureSource = "twin"
    next_tick: int = Field(ge=0, description="the tick number the next tick's request carries")
    after_state_seq: int | None = Field(None, ge=0, description="the state the last tick acted on: the next acts on a later one")
    used_push: int | None = Field(None, ge=0, description="seq of the JacobianPush the last tick used (None: it queried, "
                                                           "or asked nothing)")


class JacobianPush(Message):
    """Ĵ answered ahead of the query: the request the controller's tick will make (built by the estimator from the
    context, the state and the features) and the reply `dlo estimator` gives it, its online update held until
    the controller says it used it (JacobianContext.used_push)."""

    kind: Literal["dlo.JacobianPush/v1"] = "dlo.JacobianPush/v1"
    seq: int = Field(ge=0, le=MAX_INT64, description="counts the pushes")
    context_seq: int = Field(ge=0, description="the JacobianContext it was built with")
    state_seq: int = Field(ge=0, description="the EndEffectorState ...")
    features_seq: int = Field(ge=0, description="... and the FeaturePositions it was built from")
    request: JacobianRequest
    reply: JacobianReply


class TickInputs(BaseModel):
    """What one controller tick computed from, so that a recording can be re-run exactly (`dlo replay rerun`)."""

    model_config = ConfigDict(extra="forbid")

    state_seq: int = Field(ge=0, description="seq of the EndEffectorState the tick acted on")
    features_seq: int = Field(ge=0, description="seq of the FeaturePositions the tick acted on")
    goal_time_s: Finite = Field(description="time since the goal's first tick in the goal's clock (sim time in "
                                            "sim clock, monotonic time in wall clock), s")
    reached: Literal["scored", "queried", "commanded"] = Field(
        description="how far the tick got: scored (the goal ended on this error), queried (the estimator was asked, "
                    "no command computed), commanded (the control law computed a command)")
    command_seq: int | None = Field(None, ge=0, description="seq of the VelocityCommand computed this tick, if it "
                                                            "was sent (None: held or ended instead)")
    jacobian: Literal["pushed", "queried"] | None = Field(
        None, description="how the tick got Ĵ: the estimator's push of this very request, or the query (None: not asked)")


class TickStages(BaseModel):
    """What the stages of one controller tick took, ms (time.perf_counter_ns), from the moment the tick began
    acting on a sample; a stage the tick did not reach is None. The stages do not overlap, so their sum is at
    most the tick's latency (ControllerStatus.tick_latency_s): the rest is the wait from the sample's arrival
    to the tick and the bookkeeping between the stages."""

    model_config = ConfigDict(extra="forbid")

    prepare_ms: Finite = Field(ge=0, description="the checks, the sample (sample_of), the score and the Jacobian "
                                                 "request built: up to the query (or the tick's end, when it got no "
                                                 "further), ms")
    query_ms: Finite | None = Field(None, ge=0, description="the Jacobian query on the bus: the request encoded and "
                                                            "put, the first reply received and decoded (when none "
                                                            "came: the wait until the query ended), ms")
    estimator_ms: Finite | None = Field(None, ge=0, description="within query_ms, the estimator's own work as its "
                                                                "reply says (JacobianReply.compute_ms; None: it did "
                                                                "not say); query_ms - estimator_ms is the transport, "
                                                                "the scheduling and the JSON of both ends, ms")
    law_ms: Finite | None = Field(None, ge=0, description="the control law on the reply (GoalRun.decide), ms")
    publish_ms: Finite | None = Field(None, ge=0, description="the tick's VelocityCommand built and put (a zero one "
                                                              "on wall clock when the tick held or the goal ended), "
                                                              "ms")


class ControllerStatus(Message):
    kind: Literal["dlo.ControllerStatus/v1"] = "dlo.ControllerStatus/v1"
    phase: Literal["idle", "running", "holding", "succeeded", "failed", "cancelled"]
    goal_id: str = Field("", max_length=100)
    task_error_m: Finite | None = Field(None, description="norm of the stacked target error, m")
    elapsed_s: Finite = Field(0.0, description="time since the goal was accepted, s")
    tick: int = Field(0, ge=0)
    tick_period_s: Finite | None = Field(None, description="time since the previous tick, s")
    tick_latency_s: Finite | None = Field(None, description="newest state sample to command, s")
    reason: str = Field("", max_length=1000, description="why it holds or stopped")
    stage: Literal["", "crossing", "approach", "start", "tracking", "recovering"] = Field(
        "", description="while running: crossing (snapping a planar object to the goal's side), approach (driving "
                        "the ends to the poses the goal's shape implies), start (bending a straight object toward the "
                        "goal's chord pose), tracking (eq. 13), recovering (after a stuck error)")
    stage_reason: str = Field("", max_length=1000, description="why the goal is in that stage")
    last_outcome: GoalOutcome | None = None
    last_response: GoalResponse | None = Field(
        None, description="the answer to the latest goal received, repeated so a client that missed it can read it")
    inputs: TickInputs | None = Field(None, description="what this tick computed from (None: it used no sample)")
    stages: TickStages | None = Field(None, description="what this tick's stages took (None: it acted on no sample, "
                                                        "or it was recorded before ticks were timed)")


class CameraFrame(Message):
    """One compressed camera image, with what is needed to back-project it."""

    max_json_bytes: ClassVar[int] = 48_000_000  # its two images, base64

    kind: Literal["dlo.CameraFrame/v1"] = "dlo.CameraFrame/v1"
    seq: int = Field(ge=0)
    camera: str = Field("top", max_length=50)
    width: int = Field(gt=0, le=8192)
    height: int = Field(gt=0, le=8192)
    encoding: Literal["jpeg", "png"]
    data_b64: str = Field(max_length=20_000_000, description="base64 of the encoded colour image")
    depth_b64: str | None = Field(None, max_length=20_000_000, description="base64 of a 16-bit PNG depth image")
    depth_scale_m: Finite = Field(0.001, gt=0, description="metres per depth unit")
    intrinsics: Annotated[list[Annotated[list[Finite], Field(min_length=3, max_length=3)]], Field(min_length=3, max_length=3)] = Field(
        description="3×3 camera matrix K, pixels")
    distortion: list[Finite] = Field(default_factory=list, max_length=14, description="OpenCV distortion coefficients")
    world_from_camera: Annotated[list[Annotated[list[Finite], Field(min_length=4, max_length=4)]], Field(min_length=4, max_length=4)] = Field(
        description="4×4 pose of the camera in the world frame (OpenCV axes: x right, y down, z forward), m")
    step: int | None = Field(None, ge=0, description="twin control step the frame shows (lockstep)")
    sim_time_s: Finite | None = Field(None, description="simulated time of the frame, s (twin only)")
    plane_z_m: Finite | None = Field(None, description="2D tasks: world z of the plane the marker centres lie in, m "
                                                       "(None: take it from the calibration)")
    marker_radius_m: Finite | None = Field(None, gt=0, description="radius of the spherical markers in view, m, "
                                                                   "when the publisher knows it (the twin)")
    capture_ns: int | None = Field(None, ge=0, description="when the camera took the frame, ns since the Unix epoch "
                                                           "(stamp_ns is when this message was published)")


class ServiceHealth(Message):
    kind: Literal["dlo.ServiceHealth/v1"] = "dlo.ServiceHealth/v1"
    service: str = Field(max_length=100)
    state: Literal["starting", "running", "degraded", "stopping", "error"]
    detail: str = Field("", max_length=1000)
    pid: int = Field(0, ge=0)
    settings: dict[str, Any] | None = Field(None, description="the service's effective configuration (its pydantic "
                                                              "config as JSON), published when it starts running")


class RobotFault(Message):
    """robot_io's fault state: published when a fault latches (stopped; nothing moves until cleared) and
    when it is cleared; also the reply to a ClearFault request."""

    kind: Literal["dlo.RobotFault/v1"] = "dlo.RobotFault/v1"
    backend: str = Field(max_length=50, description="the robot_io backend, e.g. ur5")
    fault: str = Field("", max_length=500, description="the latched fault; empty: none, it may move on the next command")
    detail: str = Field("", max_length=1000, description="what a clear did, or why it was refused")


class ClearFault(Message):
    """An operator clears robot_io's latched fault (`dlo robot clear`)."""

    kind: Literal["dlo.ClearFault/v1"] = "dlo.ClearFault/v1"
    operator: str = Field("", max_length=100, description="who clears, for the record")


class UnlockProtectiveStop(Message):
    """Someone with the right to (the `safety` role) unlocks a UR protective stop through the dashboard server,
    then clears (`dlo robot unlock`); never within UR's 5 s of the stop."""

    kind: Literal["dlo.UnlockProtectiveStop/v1"] = "dlo.UnlockProtectiveStop/v1"
    operator: str = Field(min_length=1, max_length=100, description="who unlocks, for the record")


class RobotRequest(Message):
    """An operator asks robot_io to home the robot or reset the object (`dlo robot home|reset`)."""

    kind: Literal["dlo.RobotRequest/v1"] = "dlo.RobotRequest/v1"
    request_id: str = Field(min_length=1, max_length=100)
    operator: str = Field("", max_length=100, description="who asks, for the record")


class RobotResponse(Message):
    """robot_io's answer to a RobotRequest: refused (with why), accepted, then done or failed."""

    kind: Literal["dlo.RobotResponse/v1"] = "dlo.RobotResponse/v1"
    request_id: str = Field(max_length=100)
    operation: Literal["home", "reset"]
    accepted: bool
    done: bool = Field(False, description="the operation is over (the robot is home; the object is reset)")
    reason: str = Field("", max_length=1000, description="why it was refused or failed, or what was done")


class InvalidMessage(Message):
    """What the recorder writes for a payload that failed to decode or validate."""

    kind: Literal["dlo.InvalidMessage/v1"] = "dlo.InvalidMessage/v1"
    key: str = Field(max_length=1000)
    error: str = Field(max_length=5000)
    payload_b64: str = Field(description="the received bytes, base64 (of a payload longer than its message may be: "
                                         "its first MAX_JSON_BYTES only)")
    size_bytes: int | None = Field(None, ge=0, description="how long the payload was, bytes, when only its start is kept")


class RecordingGap(Message):
    """What the recorder writes for samples it missed and could not recover from the publisher's history.

    Sequence numbers are the publisher's Zenoh sample numbers (`source_sn`; each recorded message carries
    its own in the MCAP `sequence` field), counted per publisher from 0."""

    kind: Literal["dlo.RecordingGap/v1"] = "dlo.RecordingGap/v1"
    key: str = Field(max_length=1000, description="key of the missed samples ('' if the publisher was never heard)")
    source: str = Field(max_length=200, description="the publisher (Zenoh entity global id)")
    first_sn: int | None = Field(None, ge=0, description="first missed sequence number, if known")
    last_sn: int | None = Field(None, ge=0, description="last missed sequence number, if known")
    count: int = Field(ge=1, description="how many samples were missed")


ALL_MESSAGES: tuple[type[Message], ...] = (
    FeaturePositions, EndEffectorState, VelocityCommand, GoalShape, GoalCancel, GoalResponse, GoalOutcome,
    Transition, JacobianRequest, JacobianReply, JacobianContext, JacobianPush, ControllerStatus, CameraFrame, ServiceHealth,
    InvalidMessage,
    RobotFault, ClearFault, UnlockProtectiveStop, RobotRequest, RobotResponse, RecordingGap,
)
