"""`dlo ur-sim` as a separate process for tests (ur-rtde holds the GIL while it connects, so the stand-in
cannot share a process with it), on a random 127.x.y.z address: UR's ports are fixed."""

from __future__ import annotations

import random
import subprocess

from conftest import dlo_process
from services.processes import stop_process, wait_for_port
from services.ur_sim.server import FAULT_PORT, send_fault


def random_loopback() -> str:
    """A loopback address no other test run is likely to use (never 127.0.0.1: ur-rtde treats it apart)."""
    return f"127.{random.randint(1, 254)}.{random.randint(0, 255)}.{random.randint(2, 254)}"


class StandIn:
    def __init__(self, *args: str, host: str | None = None):
        self.host = host or random_loopback()
        self.proc = dlo_process("ur-sim", "--host", self.host, *args, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True)
        try:
            wait_for_port(FAULT_PORT, host=self.host)
        except TimeoutError:
            self.close()
            raise

    def fault(self, command: str, *args: str) -> dict:
        return send_fault(self.host, command, *args)

    def status(self) -> dict:
        return self.fault("status")

    def kill(self) -> None:
        self.proc.kill()
        self.proc.wait()

    def close(self) -> str:
        """Stop it; returns its log."""
        stop_process(self.proc)
        return self.proc.stdout.read() if self.proc.stdout else ""
