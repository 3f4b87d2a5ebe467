"""Lighting group: which lights are on, their poses and their colours.

Light colours and ``light_active`` take effect at the next render; moved or turned lights need
``mj_forward`` (the env's reset does it) or the old pose is drawn.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from robo_asym.randomisation.group import RandomisationGroup, axis_angle_quat, random_unit
from robo_asym.randomisation.params import IntRange, Range

_COLOURS = ("diffuse", "ambient", "specular")


@dataclass
class LightingParams:
    values: dict[str, np.ndarray]  # light_* field -> the full (nlight, ...) array to write
    scales: dict[str, np.ndarray]  # "diffuse" / "ambient" / "specular" -> per-light factor
    active: int  # how many lights are on


class LightingGroup(RandomisationGroup):
    """A random subset of ``active`` lights on, each moved and turned, colours scaled by log factors."""

    name = "lighting"
    sweep_factor = "lighting"
    params = {
        "active": IntRange(minimum=1),
        "position": Range(),
        "direction_deg": Range(),
        "diffuse": Range("log"),
        "ambient": Range("log"),
        "specular": Range("log"),
    }
    fields = ("light_pos", "light_dir", "light_diffuse", "light_ambient", "light_specular", "light_active")

    def sample(self, spec: Mapping[str, Any], strength: float, rng: np.random.Generator) -> LightingParams:
        d, n = self.defaults, self.model.nlight
        lo, hi = spec["active"]
        k = int(rng.integers(min(lo, n), min(hi, n) + 1))
        on = np.zeros(n, dtype=np.uint8)
        on[rng.choice(n, size=k, replace=False)] = 1
        pos = d["light_pos"].copy()
        dirs = d["light_dir"].copy()
        for i in range(n):
            pos[i] += random_unit(rng) * self.params["position"].draw(rng, spec["position"], strength)
            axis = random_unit(rng)  # drawn before the angle
            angle = np.deg2rad(self.params["direction_deg"].draw(rng, spec["direction_deg"], strength))
            q = axis_angle_quat(axis, angle)
            v = np.empty(3)
            mujoco.mju_rotVecQuat(v, dirs[i], q)
            dirs[i] = v
        out = LightingParams(values={"light_pos": pos, "light_dir": dirs, "light_active": on}, scales={}, active=k)
        for key in _COLOURS:
            factors = self.params[key].draw_many(rng, spec[key], strength, n)
            out.values[f"light_{key}"] = np.clip(d[f"light_{key}"] * factors[:, None], 0.0, 2.0)
            out.scales[key] = factors
        return out

    def apply(self, params: LightingParams) -> None:
        for name, value in params.values.items():
            getattr(self.model, name)[:] = value

    def summary(self, params: LightingParams) -> dict[str, float | str]:
        out: dict[str, float | str] = {f"lighting/{k}_scale_mean": float(f.mean()) for k, f in params.scales.items()}
        out["lighting/active"] = float(params.active)
        return out
