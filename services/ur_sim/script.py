"""ur-rtde's control script (rtde_control.script, uploaded on port 30002), emulated: its main loop runs once a
controller cycle and talks to ur-rtde through the RTDE registers.

The handshake (from the script and RTDEControlInterface::sendCommand): the script writes 1 (ready) to
output_int_register_0; the client writes a command id to input_int_register_0 and its arguments to
input_double_register_0..; a realtime command (speedL ...) is taken and the script stays ready; any other
command is run once and answered with 2 (done), and the client then writes 0 (clear), after which the
script is ready again. Register numbers are offset by the script's `reg_offset_int` / `reg_offset_float`
(24 with FLAG_UPPER_RANGE_REGISTERS). A watchdog set by `setWatchdog` (`rtde_set_watchdog(..., "stop")`)
stops the program when input_int_register_0 is not written that often: ur-rtde's kickWatchdog writes it.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from services.ur_sim.arm import ArmModel

SPEEDJ, SPEEDL, SPEED_STOP, STOPL, SET_WATCHDOG, IS_POSE_WITHIN_SAFETY_LIMITS, STOP_SCRIPT = 9, 10, 15, 33, 35, 36, 255
# the script's own list of realtime commands: processed and ready again in the same cycle, never "done"
REALTIME = frozenset({24, 11, 9, 10, 6, 25, 26, 27, 38, 58, 66, 67, 68, 69, 70, 71})
READY, DONE = 1, 2
RUNTIME_STOPPED, RUNTIME_PLAYING = 1, 2
EMULATED = {SPEEDL: "speedL", SPEED_STOP: "speedStop", STOPL: "stopL", SET_WATCHDOG: "setWatchdog",
            IS_POSE_WITHIN_SAFETY_LIMITS: "isPoseWithinSafetyLimits", STOP_SCRIPT: "stopScript"}


def register_offset(script: str) -> int:
    """The int register offset ur-rtde injected into its script (0, or 24 for the upper range)."""
    found = re.search(r"global reg_offset_int\s*=\s*(\d+)", script)
    return int(found.group(1)) if found else 0


def is_rtde_control_script(script: str) -> bool:
    return "def rtde_control():" in script and "rtde_cmd()" in script


@dataclass
class ControlScript:
    """The running program's state: runtime state, the registers it writes, its watchdog."""

    offset: int = 0
    running: bool = False
    executing: bool = False
    out_int: list[int] = field(default_factory=lambda: [0] * 48)
    out_double: list[float] = field(default_factory=lambda: [0.0] * 48)
    watchdog_hz: float = 0.0
    watchdog_fed_s: float = 0.0
    watchdog_max_gap_s: float = 0.0  # the longest time between two writes while the watchdog was set
    stop_reason: str = ""
    log: list[str] = field(default_factory=list)  # what the script says (its textmsg), for the stand-in's log

    @property
    def runtime_state(self) -> int:
        return RUNTIME_PLAYING if self.running else RUNTIME_STOPPED

    def start(self, offset: int, now_s: float) -> None:
        self.offset, self.running, self.executing = offset, True, False
        self.watchdog_hz, self.watchdog_fed_s, self.stop_reason = 0.0, now_s, ""
        self.out_int[offset + 2] = 65536  # reset_async_progress(): no async operation
        self.out_int[offset] = READY
        self.log.append("RTDE Control Script Loaded")

    def stop(self, arm: ArmModel, reason: str, deceleration_m_s2: float) -> None:
        """The program ends (stop script, watchdog, a stop from the pendant or the safety system)."""
        if self.running:
            self.running, self.stop_reason = False, reason
            self.watchdog_hz = 0.0
            arm.stopl(deceleration_m_s2)
            self.log.append(f"program stopped: {reason}")

    def feed(self, now_s: float) -> None:
        """input_int_register_<offset> was written by a client."""
        if self.running and self.watchdog_hz > 0:
            self.watchdog_max_gap_s = max(self.watchdog_max_gap_s, now_s - self.watchdog_fed_s)
        self.watchdog_fed_s = now_s

    def cycle(self, arm: ArmModel, in_int: list[int], in_double: list[float], now_s: float,
              program_stop_deceleration_m_s2: float) -> None:
        """One pass of the script's main loop (it ends with sync(): one per controller cycle)."""
        if not self.running:
            return
        if self.watchdog_hz > 0 and now_s - self.watchdog_fed_s > 1.0 / self.watchdog_hz:
            self.stop(arm, f"RTDE watchdog: input_int_register_{self.offset} not written for "
                           f"{now_s - self.watchdog_fed_s:.3f} s (min {self.watchdog_hz:g} Hz)", program_stop_deceleration_m_s2)
            return
        cmd = in_int[self.offset]
        if cmd in REALTIME:
            self._process(cmd, arm, in_double, now_s)
            self.out_int[self.offset] = READY
        elif cmd == 0:
            self.executing = False
            self.out_int[self.offset] = READY
        else:
            if not self.executing:
                if not self._process(cmd, arm, in_double, now_s):
                    self.stop(arm, "stopScript", program_stop_deceleration_m_s2)
                    return
            self.executing = True

    def _process(self, cmd: int, arm: ArmModel, in_double: list[float], now_s: float) -> bool:
        """The script's process_cmd: False when the program is to end."""
        f = [in_double[self.offset + i] for i in range(14)]
        if cmd == SPEEDL:
            arm.speedl(np.array(f[:6]), f[6])
        elif cmd in (SPEED_STOP, STOPL):
            arm.stopl(f[0])
        elif cmd == SET_WATCHDOG:
            self.watchdog_hz, self.watchdog_fed_s = f[0], now_s
        elif cmd == IS_POSE_WITHIN_SAFETY_LIMITS:
            self.out_int[self.offset + 1] = int(arm.pose_within_safety_limits(np.array(f[:6])))
        elif cmd == STOP_SCRIPT:
            self.log.append("Received stop script!")
            return False
        else:
            self.log.append(f"command {cmd} is not emulated by the stand-in (only {', '.join(EMULATED.values())})")
        if cmd not in REALTIME:
            self.out_int[self.offset] = DONE
        return True
