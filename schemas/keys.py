"""Every key expression of the system. All live under dlo/<rig>/…; `rig` is `sim` unless told otherwise."""

from __future__ import annotations

from dataclasses import dataclass

from schemas import messages as m

DEFAULT_RIG = "sim"


@dataclass(frozen=True)
class Key:
    """A key relative to the rig root, the message it carries and how it is used."""

    suffix: str
    message: type[m.Message]
    usage: str
    reply: type[m.Message] | None = None
    realtime: bool = False
    """Real-time topics drop under congestion rather than block their publisher: a slow subscriber never
    stalls a control loop (the recorder recovers what it missed from the publisher's history)."""
    loop: bool = False
    """A key of the 10 Hz loop: sent at Zenoh's interactive-high priority, ahead of everything else on every link,
    so a big payload on another key (a 10 MB goal, a camera frame) never delays it."""
    writers: tuple[str, ...] = ()
    """The roles that put it (a queryable: that serve it); on a secure bus nobody else may."""
    askers: tuple[str, ...] = ()
    """A queryable: the roles that may query it."""

    def on(self, rig: str = DEFAULT_RIG) -> str:
        return f"dlo/{rig}/{self.suffix}"


FEATURES_TWIN = Key("features/twin", m.FeaturePositions, "twin's ground-truth feature positions, 10 Hz or per step",
                    realtime=True, loop=True, writers=("robot_io",))
FEATURES_VISION = Key("features/vision", m.FeaturePositions, "feature positions detected in camera frames",
                      realtime=True, loop=True, writers=("vision",))


ROBOT_STATE = Key("robot/state", m.EndEffectorState, "end-effector state from robot_io, 10 Hz or per step", realtime=True,
                  loop=True, writers=("robot_io",))
ROBOT_COMMAND = Key("robot/command", m.VelocityCommand, "velocity command to robot_io", realtime=True,
                    loop=True, writers=("controller",))
GOAL = Key("goal", m.GoalShape, "operator puts a goal shape here", writers=("operator",))
GOAL_CANCEL = Key("goal/cancel", m.GoalCancel, "operator cancels the running goal", writers=("operator",))
GOAL_RESPONSE = Key("goal/response", m.GoalResponse, "controller accepts or rejects each goal", writers=("controller",))
GOAL_OUTCOME = Key("goal/outcome", m.GoalOutcome, "controller reports how a goal ended (the supervisor: a goal a "
                   "service's exit ended)", writers=("controller", "supervisor"))
CONTROLLER_STATUS = Key("controller/status", m.ControllerStatus, "controller phase and task error, every tick",
                        writers=("controller",))
JACOBIAN = Key("estimator/jacobian", m.JacobianRequest, "queryable: Jacobian request, JacobianReply back", reply=m.JacobianReply,
               loop=True, writers=("estimator",), askers=("controller",))
JACOBIAN_CONTEXT = Key("estimator/context", m.JacobianContext, "controller: what its next tick will ask besides the new "
                       "state and features, and the push its last tick used", loop=True, writers=("controller",))
JACOBIAN_PUSH = Key("estimator/push", m.JacobianPush, "estimator: Ĵ of the request the controller's next tick will make, "
                    "put the moment its state and features arrive", realtime=True, loop=True, writers=("estimator",))
JACOBIAN_REQUEST_LOG = Key("estimator/log/request", m.JacobianRequest, "estimator republishes every request it served",
                           writers=("estimator",))
JACOBIAN_REPLY_LOG = Key("estimator/log/reply", m.JacobianReply, "estimator republishes every reply it sent",
                         writers=("estimator",))
CAMERA_FRAME = Key("camera/frame", m.CameraFrame, "compressed camera frames with intrinsics and pose", realtime=True,
                   writers=("robot_io",))
ROBOT_FAULT = Key("robot/fault", m.RobotFault, "robot_io latched a fault (stopped until cleared), or cleared it",
                  writers=("robot_io",))
ROBOT_CLEAR = Key("robot/clear", m.ClearFault, "queryable: operator clears a latched fault, RobotFault back",
                  reply=m.RobotFault, writers=("robot_io",), askers=("operator",))
ROBOT_UNLOCK = Key("robot/unlock", m.UnlockProtectiveStop, "queryable: the safety role unlocks a UR protective stop "
                   "(not within 5 s of it), then clears; RobotFault back", reply=m.RobotFault, writers=("robot_io",),
                   askers=("safety",))
ROBOT_HOME = Key("robot/home", m.RobotRequest, "operator: drive the ends to the rig's home pose at bounded speed",
                 writers=("operator",))
ROBOT_RESET = Key("robot/reset", m.RobotRequest, "operator: put the twin's object back to its straight start (a real rig refuses)",
                  writers=("operator",))
ROBOT_RESPONSE = Key("robot/response", m.RobotResponse, "robot_io answers each home or reset request",
                     writers=("robot_io",))
HEALTH = Key("health/*", m.ServiceHealth, "each service's health, on health/<service> (only its own)")
ALIVE = "alive"
"""Liveliness tokens: dlo/<rig>/alive/<service> exists while the service runs (only the service holds it)."""
SERVICES = ("controller", "robot_io", "estimator", "vision", "recorder")
"""The long-running services: each puts its own health and holds its own liveliness token."""
CLIENTS = ("operator", "viewer", "supervisor", "safety")
"""The other roles: the operator acts on goals and the robot, the viewer only reads, the supervisor (of `dlo up`)
reports the outcome of a goal a service's exit ended, and safety (whoever may release an arm's protective stop
from afar) unlocks a protective stop."""

ALL_KEYS: tuple[Key, ...] = (
    FEATURES_TWIN, FEATURES_VISION, ROBOT_STATE, ROBOT_COMMAND, GOAL, GOAL_CANCEL, GOAL_RESPONSE, GOAL_OUTCOME,
    CONTROLLER_STATUS, JACOBIAN, JACOBIAN_CONTEXT, JACOBIAN_PUSH, JACOBIAN_REQUEST_LOG, JACOBIAN_REPLY_LOG, CAMERA_FRAME, HEALTH,
    ROBOT_FAULT, ROBOT_CLEAR, ROBOT_UNLOCK, ROBOT_HOME, ROBOT_RESET, ROBOT_RESPONSE,
)


ACTING_KEYS: tuple[Key, ...] = (ROBOT_COMMAND, ROBOT_STATE, FEATURES_TWIN, FEATURES_VISION, GOAL, GOAL_CANCEL,
                                ROBOT_HOME, ROBOT_RESET, JACOBIAN_CONTEXT, JACOBIAN_PUSH)
"""What a running loop acts on: `dlo replay play` puts none of them onto a running rig unless told so by name."""


def health_key(service: str, rig: str = DEFAULT_RIG) -> str:
    return f"dlo/{rig}/health/{service}"


def alive_key(service: str, rig: str = DEFAULT_RIG) -> str:
    return f"dlo/{rig}/{ALIVE}/{service}"


def message_for_key(key: str) -> type[m.Message] | None:
    """The message type a concrete key carries (dlo/<rig>/<suffix>), or None for an unknown key."""
    parts = key.split("/", 2)
    if len(parts) < 3 or parts[0] != "dlo":
        return None
    suffix = parts[2]
    for k in ALL_KEYS:
        if k.suffix == suffix or (k.suffix.endswith("/*") and suffix.startswith(k.suffix[:-1]) and "/" not in suffix[len(k.suffix) - 1:]):
            return k.message
    return None


def features_key(source: str) -> Key:
    """The feature key of `source` ("twin" or "vision", services/core/choices.FeatureSource)."""
    return {"twin": FEATURES_TWIN, "vision": FEATURES_VISION}[source]
