"""The objects the twin can simulate: their parameters, the training and held-out catalogue, random draws.

    resolve_dlo("train")          # the 10 training objects, 0.4 to 1.0 m
    resolve_dlo("test")           # [the held-out object the experiments use] (test-0, 0.55 m)
    resolve_dlo("held-out")       # every held-out object (test-0, test-1)
    resolve_dlo("train-3")        # one catalogue object by name
    resolve_dlo("any", seed=7)    # a new object drawn from the training distribution (the name is ignored)
    resolve_dlo("random-7")       # the same object, by its name (ood-7: ood_dlo(7))
    ood_dlo(7)                    # a new object from outside the training ranges (`dlo sweep --dlo ood`)

Lying on a table (2D) with no gravity in the plane, a rod's equilibrium does not depend on the scale of
its bending stiffness EI, and a uniform rest curvature κ₀ with a uniform EI does not change it either
(the energy ∫EI(θ' − κ₀)²/2 then differs only by a term fixed by the end angles): what shapes a planar
rod beyond its length is how EI·κ₀ and EI vary along it. So 2D objects differ by length, a rest curvature
that changes along the object and a stiffness gradient; hanging (3D) objects also by EI and weight.
"""

from __future__ import annotations

import re

import numpy as np
from pydantic import BaseModel, Field


class DLOParams(BaseModel):
    """An elastic rod: geometry, stiffness and weight. Arc length s runs from end 0 (s = 0) to end 1 (s = L)."""

    name: str = Field("custom", max_length=100)
    length_m: float = Field(0.6, ge=0.1, le=2.0, description="rest length L, m")
    diameter_m: float = Field(0.01, gt=0.0, le=0.05, description="diameter, m (drawing and inertia)")
    bending_stiffness_nm2: float = Field(0.01, gt=0.0, le=10.0, description="EI at end 0, N·m²")
    stiffness_ratio: float = Field(1.0, ge=0.1, le=10.0,
                                   description="EI(L) / EI(0); EI varies geometrically along s")
    twist_ratio: float = Field(0.77, gt=0.0, le=10.0, description="torsional stiffness GJ / EI (0.77: ν = 0.3)")
    rest_curvature_1_m: float = Field(0.0, ge=-10.0, le=10.0,
                                      description="rest curvature at end 0, 1/m, about the material z axis "
                                                  "(the table normal at the straight start)")
    rest_curvature_end_1_m: float | None = Field(None, ge=-10.0, le=10.0,
                                                 description="rest curvature at end 1, 1/m; None: the same as "
                                                             "at end 0 (linear in s in between)")
    mass_per_length_kg_m: float = Field(0.05, gt=0.0, le=5.0, description="linear density, kg/m")

    def bending_stiffness_at(self, s_m: np.ndarray) -> np.ndarray:
        """EI(s), N·m²."""
        return self.bending_stiffness_nm2 * self.stiffness_ratio ** (np.asarray(s_m) / self.length_m)

    def rest_curvature_at(self, s_m: np.ndarray) -> np.ndarray:
        """κ₀(s), 1/m."""
        end = self.rest_curvature_1_m if self.rest_curvature_end_1_m is None else self.rest_curvature_end_1_m
        return self.rest_curvature_1_m + (end - self.rest_curvature_1_m) * np.asarray(s_m) / self.length_m


TRAIN_LENGTHS_M = np.linspace(0.4, 1.0, 10)
# Diameters as the authors' training rods (mm), shuffled against length so neither explains the other.
TRAIN_DIAMETERS_MM = (20, 6, 16, 8, 18, 18, 30, 10, 8, 14)
# Rest curvature × L at end 0 (rad; it falls linearly to -1/2 of that at end 1) and the stiffness
# gradient of each training rod: the 2D variety.
TRAIN_REST_ANGLE_RAD = (0.1, 0.6, -0.4, 0.25, -0.8, 0.45, -0.15, 0.9, -0.6, 0.3)
TRAIN_STIFFNESS_RATIO = (1.0, 0.5, 2.0, 1.5, 0.7, 3.0, 1.0, 0.4, 1.3, 2.5)
TRAIN_EI_NM2 = (0.010, 0.008, 0.012, 0.010, 0.015, 0.009, 0.011, 0.013, 0.010, 0.012)


def _train(i: int) -> DLOParams:
    length = float(TRAIN_LENGTHS_M[i])
    return DLOParams(
        name=f"train-{i}", length_m=round(length, 4), diameter_m=TRAIN_DIAMETERS_MM[i] / 1000,
        bending_stiffness_nm2=TRAIN_EI_NM2[i], stiffness_ratio=TRAIN_STIFFNESS_RATIO[i],
        rest_curvature_1_m=round(TRAIN_REST_ANGLE_RAD[i] / length, 4),
        rest_curvature_end_1_m=round(-0.5 * TRAIN_REST_ANGLE_RAD[i] / length, 4),
        mass_per_length_kg_m=round(0.03 + 0.002 * TRAIN_DIAMETERS_MM[i], 4),
    )


TRAIN: tuple[DLOParams, ...] = tuple(_train(i) for i in range(10))
HELD_OUT: tuple[DLOParams, ...] = (
    DLOParams(name="test-0", length_m=0.55, diameter_m=0.008, bending_stiffness_nm2=0.011, stiffness_ratio=1.2,
              rest_curvature_1_m=0.35 / 0.55, rest_curvature_end_1_m=-0.1 / 0.55, mass_per_length_kg_m=0.045),
    DLOParams(name="test-1", length_m=0.9, diameter_m=0.012, bending_stiffness_nm2=0.009, stiffness_ratio=0.6,
              rest_curvature_1_m=-0.5 / 0.9, rest_curvature_end_1_m=0.2 / 0.9, mass_per_length_kg_m=0.055),
)
CATALOGUE: dict[str, DLOParams] = {d.name: d for d in TRAIN + HELD_OUT}


def random_dlo(seed: int) -> DLOParams:
    """A new object drawn from the distribution the training objects span (same seed, same object)."""
    rng = np.random.default_rng([seed, 0xD10])
    length = float(rng.uniform(0.4, 1.0))
    diameter_mm = float(rng.uniform(5, 30))
    return DLOParams(
        name=f"random-{seed}", length_m=round(length, 4), diameter_m=round(diameter_mm / 1000, 4),
        bending_stiffness_nm2=round(float(rng.uniform(0.008, 0.015)), 5),
        stiffness_ratio=round(float(np.exp(rng.uniform(np.log(0.4), np.log(3.0)))), 4),
        rest_curvature_1_m=round(float(rng.uniform(-0.9, 0.9)) / length, 4),
        rest_curvature_end_1_m=round(float(rng.uniform(-0.9, 0.9)) / length, 4),
        mass_per_length_kg_m=round(0.03 + 0.002 * diameter_mm, 4),
    )


def ood_dlo(seed: int) -> DLOParams:
    """A new object from outside the training ranges (same seed, same object): shorter or longer (0.3-0.38 m
    or 1.05-1.2 m against 0.4-1.0 m), softer or stiffer (EI × 0.3-0.6 or × 1.6-3), and more curved at rest
    (1.0-1.6 rad over its length against at most 0.9): where online learning has to adapt."""
    rng = np.random.default_rng([seed, 0x00D])
    length = float(rng.uniform(0.3, 0.38) if rng.random() < 0.5 else rng.uniform(1.05, 1.2))
    diameter_mm = float(rng.uniform(5, 30))
    ei = float(rng.uniform(0.008, 0.015)) * float(rng.uniform(0.3, 0.6) if rng.random() < 0.5 else rng.uniform(1.6, 3.0))
    curl = lambda: float(rng.choice([-1, 1]) * rng.uniform(1.0, 1.6)) / length  # noqa: E731
    return DLOParams(
        name=f"ood-{seed}", length_m=round(length, 4), diameter_m=round(diameter_mm / 1000, 4),
        bending_stiffness_nm2=round(ei, 5), stiffness_ratio=round(float(np.exp(rng.uniform(np.log(0.4), np.log(3.0)))), 4),
        rest_curvature_1_m=round(curl(), 4), rest_curvature_end_1_m=round(curl(), 4),
        mass_per_length_kg_m=round(0.03 + 0.002 * diameter_mm, 4),
    )


def resolve_dlo(name: str = "test", seed: int | None = None) -> list[DLOParams]:
    """The objects a `--dlo NAME [--dlo-seed N]` option means (see the module docstring). Always a list."""
    if seed is not None:
        return [random_dlo(seed)]
    if name == "train":
        return list(TRAIN)
    if name == "test":
        return [HELD_OUT[0]]
    if name == "held-out":
        return list(HELD_OUT)
    if name in CATALOGUE:
        return [CATALOGUE[name]]
    drawn = re.fullmatch(r"(random|ood)-(\d+)", name)
    if drawn:
        return [(random_dlo if drawn.group(1) == "random" else ood_dlo)(int(drawn.group(2)))]
    raise ValueError(f"unknown object {name!r}; choose train, test, held-out, random-N, ood-N or one of "
                     f"{', '.join(CATALOGUE)}")


def resolve_one(name: str = "test", seed: int | None = None) -> DLOParams:
    """The single object `--dlo NAME [--dlo-seed N]` names; NAME must not mean several objects."""
    objects = resolve_dlo(name, seed)
    if len(objects) != 1:
        raise ValueError(f"--dlo {name} means {len(objects)} objects; name one (e.g. test, train-3)")
    return objects[0]
