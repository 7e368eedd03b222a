"""What a service's unexpected exit did to the goal that was running (pure).

Only the controller holds a goal: when it dies, the goal dies with it and nobody else would say so. The
supervisor saw the exit and knows whether it restarts the controller, so it publishes the outcome, from the
controller's last status. A service restarted the controller rides out (estimator, vision and router
restarts: it holds, then goes on); one whose exit stops the stack (robot_io) ends the goal, and the
supervisor says so before it stops the controller.
"""

from __future__ import annotations

import time

from schemas.messages import ControllerStatus, GoalOutcome

GOAL_SERVICE = "controller"
STATUS_FRESH_S = 2.0
"""A controller status older than this when the controller died says nothing about a goal then, s."""


def interrupted_outcome(service: str, exit_code: int, restarting: bool, status: ControllerStatus | None,
                        now_ns: int | None = None) -> GoalOutcome | None:
    """The outcome of the goal `service`'s exit interrupted, or None when it interrupted none."""
    now_ns = time.time_ns() if now_ns is None else now_ns
    if (service != GOAL_SERVICE and restarting) or status is None or status.phase not in ("running", "holding"):
        return None
    if now_ns - status.stamp_ns > STATUS_FRESH_S * 1e9:
        return None
    if service != GOAL_SERVICE:  # its exit stops the stack (robot_io: a robot must not run unsupervised)
        reason = (f"{service} lost: it exited with code {exit_code} while the goal was {status.phase}; the stack "
                  f"stops (start it again, then send the goal again)")
    else:
        what = "controller restarted" if restarting else "controller lost"
        reason = f"{what}: it exited with code {exit_code} while the goal was {status.phase}; send the goal again"
    return GoalOutcome(goal_id=status.goal_id, success=False, final_error_m=status.task_error_m,
                       elapsed_s=status.elapsed_s, result="failed", stage=status.stage, reason=reason)
