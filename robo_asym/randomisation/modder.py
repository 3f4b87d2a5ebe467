"""Sample a :class:`DomainSample` per episode, apply it to the compiled model, restore defaults.

:class:`DomainModder` is the composition of the registered randomisation groups (one module each
under ``groups/``, listed in :mod:`~robo_asym.randomisation.registry`), bound to one ``MjModel``
(and its env's renderer) at construction. Each group snapshots every field it may touch and every
``apply`` starts from those snapshots, so there is no drift over thousands of resets and
:meth:`DomainModder.restore` returns the canonical model bit for bit.

MuJoCo edits that silently do nothing unless one more call is made, and where the groups make it:
- texture pixels: ``tex_data`` reaches the image only after ``mjr_uploadTexture`` on the render
  context, which the texture group does through the env's renderer;
- body mass / inertia: the Fetch block is a "simple" body whose mass matrix MuJoCo precomputes, so the
  dynamics group calls ``mj_setConst`` after writing them (without it only gravity sees the change);
- the mocap weld's relative pose: from MuJoCo 4.0 on, ``mj_setConst`` recomputes it from ``qpos0``
  unless it is marked explicit (``eq_data[:, 11] = 0``), which the env does when it zeroes it
  (:func:`robo_asym.envs.fetch.pin_mocap_welds`); the dynamics group raises if ``mj_setConst``
  changes ``eq_data``;
- friction: a contact uses the larger of its two geoms' friction, so the dynamics group scales the
  object, table and fingers together;
- camera and light poses: they are drawn where the last ``mj_forward`` put them, so call it after
  :meth:`DomainModder.apply` (the env's reset does).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from robo_asym.randomisation.group import Binding, RandomisationGroup, TextureUploader
from robo_asym.randomisation.groups.noise import ImageNoise
from robo_asym.randomisation.registry import registered_groups
from robo_asym.randomisation.splits import Split

__all__ = ["DomainModder", "DomainSample", "ImageNoise"]


@dataclass
class DomainSample:
    """One episode's randomisation: each active group's params, ready to write into the model.

    ``params`` maps group name -> what that group's ``sample`` returned (groups at strength 0 or absent
    from the split have no entry). ``summary`` is the flat dict of floats and strings that goes into
    ``info["domain"]``.
    """

    split: str
    strengths: dict[str, float]
    params: dict[str, Any] = field(default_factory=dict)
    summary: dict[str, float | str] = field(default_factory=dict)

    @property
    def noise(self) -> dict[str, Any]:
        """The image noise for :class:`ImageNoise` (std, brightness, contrast, gains (3,)), or ``{}``."""
        return self.params.get("noise") or {}

    @property
    def action_gain(self) -> float:
        """Factor on the env's action scale (1.0 unless the dynamics group is active)."""
        dynamics = self.params.get("dynamics")
        return 1.0 if dynamics is None else float(dynamics.action_gain)


class DomainModder:
    """Applies domain samples to one model. Construct it once per (model, renderer) pair, after every build."""

    def __init__(
        self,
        model: mujoco.MjModel,
        *,
        camera_id: int,
        object_body: str | None,
        friction_geoms: tuple[str, ...],
        uploader: TextureUploader | None = None,
    ) -> None:
        self.model = model
        binding = Binding(
            camera_id=camera_id, object_body=object_body, friction_geoms=tuple(friction_geoms), uploader=uploader
        )
        #: group name -> the group bound to this model, in stream order
        self.groups: dict[str, RandomisationGroup] = {g.name: g(model, binding) for g in registered_groups()}
        #: every snapshotted field's canonical value (the groups' snapshots; read-only)
        self.defaults: dict[str, np.ndarray] = {}
        for group in self.groups.values():
            for name, value in group.defaults.items():
                self.defaults.setdefault(name, value)

    def sample(self, split: Split, strengths: Mapping[str, float], rng: np.random.Generator) -> DomainSample:
        """Draw one sample. ``strengths`` maps group -> strength (missing groups: 0, i.e. canonical).

        ``rng`` gives one draw, which seeds an independent stream per group: a group's values then do not
        depend on what the other groups randomise, so changing one group's ranges (``swap_groups``,
        per-group strengths) leaves the others' samples as they were for the same seed.
        """
        unbound = [g for g in split.groups if g not in self.groups]
        if unbound:
            raise ValueError(f"split {split.name!r} names group(s) {unbound} registered after this env was built")
        root = np.random.SeedSequence(int(rng.integers(2**63)))
        streams = root.spawn(len(self.groups))
        s = DomainSample(split=split.name, strengths={g: float(strengths.get(g, 0.0)) for g in self.groups})
        s.summary["split"] = split.name
        s.summary.update({f"strength/{g}": st for g, st in s.strengths.items()})
        for (name, group), stream in zip(self.groups.items(), streams):
            spec = split.groups.get(name)
            if spec is None or not s.strengths[name] > 0:
                continue
            s.params[name] = group.sample(spec, s.strengths[name], np.random.default_rng(stream))
            s.summary.update(group.summary(s.params[name]))
        return s

    def restore(self) -> None:
        """Write every touched field back to its canonical value (exactly)."""
        for group in self.groups.values():
            group.restore()

    def apply(self, sample: DomainSample) -> None:
        """Restore the defaults, then write ``sample``. Call ``mj_forward`` afterwards."""
        self.restore()
        for name, group in self.groups.items():
            if name in sample.params:
                group.apply(sample.params[name])

    def changed_fields(self) -> list[str]:
        """Names of model fields that differ from the canonical snapshot (for tests and debugging)."""
        return [k for k, v in self.defaults.items() if not np.array_equal(getattr(self.model, k), v)]
