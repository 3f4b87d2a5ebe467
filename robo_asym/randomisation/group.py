"""The protocol of one randomisation group (texture, colour, lighting, ...): one file per group.

A group class declares what a split may say about it (``params``), the model fields it may write
(``fields``) and the sweep factor it belongs to; an instance is the group bound to one compiled model.
Binding (the constructor) snapshots the defaults of every field the group may touch, so every
``apply`` starts from them and ``restore`` writes them back bit for bit. Construct the bound groups
after every model build (``DomainModder`` does), never reuse them across models.

Per episode: ``sample(spec, strength, rng)`` turns the split's validated entry into the group's params
(drawing only from ``rng``, the group's own stream), ``apply(params)`` writes them into the model,
``summary(params)`` gives the flat ``info["domain"]`` entries, and ``restore()`` undoes ``apply``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol

import mujoco
import numpy as np

from robo_asym.randomisation.params import Param, Range


class TextureUploader(Protocol):
    def upload_texture(self, texture_id: int) -> None: ...


@dataclass(frozen=True)
class Binding:
    """What the env tells the groups about its scene, besides the model itself."""

    camera_id: int  # the actor's camera (the one the camera group moves)
    object_body: str | None  # the manipulated body (mass randomisation), None for reach
    friction_geoms: tuple[str, ...]  # geoms whose sliding friction is scaled together
    uploader: TextureUploader | None = None  # pushes edited texture pixels to the render context


class RandomisationGroup(ABC):
    """One randomisation concern, bound to one model. Subclasses set the class attributes below."""

    #: The group's key in a split's ``groups`` and the prefix of its ``info["domain"]`` entries.
    name: ClassVar[str]
    #: parameter -> kind (:mod:`robo_asym.randomisation.params`): a split's entry must give exactly these.
    params: ClassVar[Mapping[str, Param]]
    #: The transfer-sweep factor whose level scales this group; None: only the global ``strength`` sweep.
    sweep_factor: ClassVar[str | None]
    #: Model fields the group may write: snapshotted when bound, written back by :meth:`restore`.
    fields: ClassVar[tuple[str, ...]] = ()
    #: Parameters a split's entry may leave out (they then stay out of the cleaned entry, so a group can
    #: draw for them only when given and older entries keep their draws).
    optional: ClassVar[tuple[str, ...]] = ()

    def __init__(self, model: mujoco.MjModel, binding: Binding) -> None:
        """Bind to ``model``: snapshot the defaults of :attr:`fields`."""
        self.model = model
        self.defaults: dict[str, np.ndarray] = {f: np.array(getattr(model, f), copy=True) for f in self.fields}

    # ------------------------------------------------------------------ the split's entry
    @classmethod
    def validate(cls, entry: Any, split: str = "custom") -> dict[str, Any]:
        """A split's entry for this group, cleaned; raises ValueError naming the problem and valid choices."""
        if not isinstance(entry, Mapping):
            raise ValueError(f"split {split!r}, group {cls.name!r}: expected a mapping of parameters, got {entry!r}")
        where = f"split {split!r}, group {cls.name!r}"
        unknown = set(entry) - set(cls.params)
        if unknown:
            raise ValueError(f"{where}: unknown parameter(s) {sorted(unknown)}; valid: {sorted(cls.params)}")
        missing = set(cls.params) - set(entry) - set(cls.optional)
        if missing:
            raise ValueError(f"{where}: missing parameter(s) {sorted(missing)}")
        return {k: kind.validate(entry[k], f"split {split!r}, {cls.name}.{k}")
                for k, kind in cls.params.items() if k in entry}

    @classmethod
    def log_scale_params(cls) -> tuple[str, ...]:
        """The parameters drawn as factors ``exp(+-m)`` (declared by their :class:`Range` scale)."""
        return tuple(k for k, kind in cls.params.items() if isinstance(kind, Range) and kind.log_scale)

    # ------------------------------------------------------------------ per episode
    @abstractmethod
    def sample(self, spec: Mapping[str, Any], strength: float, rng: np.random.Generator) -> Any:
        """This episode's params from the validated ``spec`` at ``strength`` > 0, drawing only from ``rng``."""

    @abstractmethod
    def apply(self, params: Any) -> None:
        """Write ``params`` into the model (the modder restores every group first)."""

    @abstractmethod
    def summary(self, params: Any) -> dict[str, float | str]:
        """Flat ``info["domain"]`` entries (floats and strings, keys prefixed with the group's name)."""

    def restore(self) -> None:
        """Write every field in :attr:`fields` back to its snapshot (exactly)."""
        for name in self.fields:
            getattr(self.model, name)[:] = self.defaults[name]


def random_unit(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random direction in 3-D (three normal draws)."""
    v = rng.standard_normal(3)
    return v / max(float(np.linalg.norm(v)), 1e-12)


def axis_angle_quat(axis: np.ndarray, angle: float) -> np.ndarray:
    q = np.empty(4)
    mujoco.mju_axisAngle2Quat(q, axis, angle)
    return q
