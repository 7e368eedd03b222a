"""What the harness can add to the twin to make it less ideal: noisy features and a late arm.

- Feature noise: the controller and the estimator see each feature coordinate with Gaussian noise of
  `feature_noise_m` (the vision pipeline's measured error on the test object, `dlo vision check`: mean
  0.48 mm in 2D and 1.46 mm in 3D, that is σ ≈ 0.4 mm and 0.9 mm per coordinate); scoring uses the true
  features.
- Actuation delay: a command reaches the robot `actuation_delay_steps` control steps after it was computed
  (as on an arm whose controller applies a command in the cycle after the state it was computed from).
  The state reports what was applied, so the online update learns from the velocity that moved the object.
Out-of-distribution objects are drawn by `dlo sweep --dlo ood` (services/robot_io/twin/catalogue.py).
Pure: the noise comes from a generator the caller seeds per case.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from pydantic import BaseModel, Field


class Realism(BaseModel):
    feature_noise_m: float = Field(0.0, ge=0, description="std of the noise on each feature coordinate seen, m (0: none)")
    actuation_delay_steps: int = Field(0, ge=0, le=10, description="commands are applied this many 0.1 s steps late")
    seed: int = Field(0, ge=0, description="the noise of case i comes from the generator seeded (seed, i)")

    def rng(self, index: int) -> np.random.Generator:
        return np.random.default_rng([self.seed, index])


def seen_features(positions: np.ndarray, noise_m: float, rng: np.random.Generator) -> np.ndarray:
    """The feature positions as a noisy sensor gives them (`positions` itself when noise_m is 0)."""
    if noise_m <= 0:
        return positions
    return positions + rng.normal(0.0, noise_m, size=np.shape(positions))


class DelayLine:
    """Commands in, the command `steps` ticks older out (zeros until the line fills)."""

    def __init__(self, steps: int, n: int):
        self._line: deque[np.ndarray] = deque(np.zeros(n) for _ in range(steps))

    def push(self, r_dot: np.ndarray) -> np.ndarray:
        self._line.append(np.asarray(r_dot, dtype=float))
        return self._line.popleft()
