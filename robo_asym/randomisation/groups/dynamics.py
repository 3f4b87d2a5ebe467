"""Dynamics group: object mass, contact friction, joint damping and the action gain, each a log factor;
optionally control latency.

- Mass and inertia: the block is a "simple" body whose mass matrix MuJoCo precomputes, so after
  writing ``body_mass`` / ``body_inertia`` the group calls ``mj_setConst``; without it gravity sees
  the new mass but inertia does not. From MuJoCo 4.0 on, ``mj_setConst`` also recomputes the relative
  pose of welds that the compiler derived from ``qpos0`` (``eq_data[:, 11]`` nonzero), which would undo
  the env's zero-offset mocap weld (:func:`robo_asym.envs.fetch.pin_mocap_welds` marks it explicit).
  The group checks that ``mj_setConst`` left ``eq_data`` as it was and raises otherwise, so a MuJoCo
  change there cannot again break the env silently.
- Friction: a contact uses the larger of its two geoms' friction, so the object, the table and the
  fingers are scaled together (scaling the object alone would do nothing where the table is higher).
- Damping and friction take effect at the next step; the action gain is read by the env's ``step``.
- Latency (optional ``latency_prob`` ``[lo, hi]`` in [0, 1]): per episode, with probability
  ``p ~ U(lo, hi) * strength`` (capped at 1) the env applies each action one step late (the previous
  step's action; a zero action on an episode's first step). Its two draws come after the four factors
  and only when the entry names it, so entries without it draw exactly what they drew before.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from robo_asym.randomisation.group import Binding, RandomisationGroup
from robo_asym.randomisation.params import Range


@dataclass
class DynamicsParams:
    object_mass_scale: float = 1.0  # object body mass and inertia
    friction_scale: float = 1.0  # sliding friction of the friction geoms
    damping_scale: float = 1.0  # every dof's damping
    action_gain: float = 1.0  # multiplies the env's action scale
    latency: bool = False  # the env applies the previous step's action


class DynamicsGroup(RandomisationGroup):
    name = "dynamics"
    sweep_factor = "dynamics"
    params = {
        "object_mass": Range("log"),
        "friction": Range("log"),
        "damping": Range("log"),
        "action_gain": Range("log"),
        "latency_prob": Range(unit=True),
    }
    #: Parameters an entry may leave out (their draws are then skipped).
    optional = ("latency_prob",)
    fields = ("body_mass", "body_inertia", "geom_friction", "dof_damping")

    def __init__(self, model: mujoco.MjModel, binding: Binding) -> None:
        super().__init__(model, binding)
        name = binding.object_body
        self.object_body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name) if name else -1
        geoms = (mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in binding.friction_geoms)
        self.friction_geoms = np.array([g for g in geoms if g >= 0], dtype=np.int64)
        self._mass_dirty = False
        self._scratch: mujoco.MjData | None = None


    def sample(self, spec: Mapping[str, Any], strength: float, rng: np.random.Generator) -> DynamicsParams:
        p = self.params
        out = DynamicsParams(  # drawn in this order
            object_mass_scale=p["object_mass"].draw(rng, spec["object_mass"], strength),
            friction_scale=p["friction"].draw(rng, spec["friction"], strength),
            damping_scale=p["damping"].draw(rng, spec["damping"], strength),
            action_gain=p["action_gain"].draw(rng, spec["action_gain"], strength),
        )
        if "latency_prob" in spec:  # after the others, and only when asked for
            prob = min(1.0, p["latency_prob"].draw(rng, spec["latency_prob"], strength))
            out.latency = bool(rng.random() < prob)
        return out

    def apply(self, params: DynamicsParams) -> None:
        m, d = self.model, self.defaults
        if params.friction_scale != 1.0 and len(self.friction_geoms):
            m.geom_friction[self.friction_geoms, 0] = d["geom_friction"][self.friction_geoms, 0] * params.friction_scale
        if params.damping_scale != 1.0:
            m.dof_damping[:] = d["dof_damping"] * params.damping_scale
        if self.object_body >= 0:
            b = self.object_body
            m.body_mass[b] = float(d["body_mass"][b] * params.object_mass_scale)
            m.body_inertia[b] = d["body_inertia"][b] * params.object_mass_scale
            self._mass_dirty = True
            self._set_const()

    def restore(self) -> None:
        m, d = self.model, self.defaults
        m.geom_friction[:] = d["geom_friction"]
        m.dof_damping[:] = d["dof_damping"]
        if self._mass_dirty:
            m.body_mass[:] = d["body_mass"]
            m.body_inertia[:] = d["body_inertia"]
            self._set_const()
            self._mass_dirty = False

    def _set_const(self) -> None:
        if self._scratch is None:
            self._scratch = mujoco.MjData(self.model)
        eq_data = self.model.eq_data.copy()
        mujoco.mj_setConst(self.model, self._scratch)
        if not np.array_equal(self.model.eq_data, eq_data):
            changed = sorted({int(i) for i in np.argwhere(self.model.eq_data != eq_data)[:, 0]})
            self.model.eq_data[:] = eq_data
            raise RuntimeError(
                f"mj_setConst (MuJoCo {mujoco.__version__}) rewrote eq_data of equality constraint(s) {changed} "
                "after a mass change: a weld whose relative pose was edited after compiling must be marked "
                "explicit (eq_data[:, 11] = 0, see robo_asym.envs.fetch.pin_mocap_welds)"
            )

    def summary(self, params: DynamicsParams) -> dict[str, float | str]:
        return {
            "dynamics/object_mass_scale": params.object_mass_scale,
            "dynamics/friction_scale": params.friction_scale,
            "dynamics/damping_scale": params.damping_scale,
            "dynamics/action_gain": params.action_gain,
            "dynamics/latency": float(params.latency),
        }
