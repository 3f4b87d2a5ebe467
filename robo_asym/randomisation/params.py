"""Typed parameter kinds of a randomisation group: how a split's entry is validated and, for ranges, drawn.

A group declares ``params: {name: kind}``; :meth:`RandomisationGroup.validate` checks a split's entry for the
group against it, and the group's ``sample`` draws numeric ranges through :meth:`Range.draw` so that the
declared scale (``"magnitude"``, ``"signed"`` or ``"log"``) is what decides how a range is used.
Kinds with ``is_path = True`` (:class:`PhotoFolder`) hold a file-system path; a relative one in a splits
file is resolved against that file's folder before validation (:func:`~robo_asym.randomisation.load_splits`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from robo_asym.randomisation.textures import load_photo_dir, load_shipped_photos, shipped_photos

#: How a :class:`Range` magnitude ``m ~ U(lo, hi) * strength`` is used.
SCALES: tuple[str, ...] = ("magnitude", "signed", "log")


class Param(Protocol):
    """One parameter of a group: ``validate`` returns the cleaned value or raises ValueError naming ``where``."""

    def validate(self, value: Any, where: str) -> Any: ...


def _pair(value: Any, where: str) -> tuple[float, float]:
    if not (isinstance(value, (list, tuple)) and len(value) == 2):
        raise ValueError(f"{where}: expected [lo, hi], got {value!r}")
    lo, hi = float(value[0]), float(value[1])
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
        raise ValueError(f"{where}: need finite lo <= hi, got {value!r}")
    return lo, hi


@dataclass(frozen=True)
class Range:
    """``[lo, hi]`` magnitudes, ``0 <= lo <= hi`` (and ``hi <= 1`` when ``unit``).

    A drawn magnitude ``m ~ U(lo, hi) * strength`` is used, by ``scale``, as ``m`` itself
    (``"magnitude"``: a std, a distance along a random direction, an angle about a random axis),
    as ``+-m`` with even odds (``"signed"``), or as the factor ``exp(+-m)`` (``"log"``).
    """

    scale: str = "magnitude"
    unit: bool = False

    def __post_init__(self) -> None:
        if self.scale not in SCALES:
            raise ValueError(f"unknown range scale {self.scale!r}; valid: {list(SCALES)}")

    @property
    def log_scale(self) -> bool:
        return self.scale == "log"

    def validate(self, value: Any, where: str) -> list[float]:
        lo, hi = _pair(value, where)
        if self.unit and (lo < 0 or hi > 1):
            raise ValueError(f"{where}: must lie in [0, 1], got {value!r}")
        if lo < 0:
            raise ValueError(f"{where}: magnitudes must be >= 0, got {value!r}")
        return [lo, hi]

    def draw(self, rng: np.random.Generator, bounds: Sequence[float], strength: float) -> float:
        """One value: the magnitude, signed magnitude or log factor (one or two draws from ``rng``)."""
        lo, hi = bounds
        m = float(rng.uniform(lo, hi)) * strength
        if self.scale == "magnitude":
            return m
        signed = m * (1.0 if rng.random() < 0.5 else -1.0)
        return float(np.exp(signed)) if self.scale == "log" else signed

    def draw_many(self, rng: np.random.Generator, bounds: Sequence[float], strength: float, n: int) -> np.ndarray:
        """``n`` independent values as a float64 array (log factors exponentiated as one array)."""
        if self.scale != "log":
            return np.array([self.draw(rng, bounds, strength) for _ in range(n)])
        signed = Range("signed")
        return np.exp(np.array([signed.draw(rng, bounds, strength) for _ in range(n)]))


@dataclass(frozen=True)
class IntRange:
    """``[lo, hi]`` whole numbers, ``minimum <= lo <= hi``."""

    minimum: int = 1

    def validate(self, value: Any, where: str) -> list[int]:
        lo, hi = _pair(value, where)
        if lo < self.minimum or lo != int(lo) or hi != int(hi):
            raise ValueError(f"{where}: need whole numbers >= {self.minimum}, got {value!r}")
        return [int(lo), int(hi)]


@dataclass(frozen=True)
class Number:
    """One number in ``[minimum, maximum]``."""

    minimum: float
    maximum: float

    def validate(self, value: Any, where: str) -> float:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
        if not ok or not self.minimum <= value <= self.maximum:
            raise ValueError(f"{where}: expected a number in [{self.minimum}, {self.maximum}], got {value!r}")
        return value


@dataclass(frozen=True)
class Hues:
    """A non-empty list of ``[lo, hi]`` hue intervals in [0, 1]."""

    def validate(self, value: Any, where: str) -> list[list[float]]:
        if not isinstance(value, (list, tuple)) or not value:
            raise ValueError(f"{where}: expected a non-empty list of [lo, hi] hue intervals")
        intervals = [_pair(v, where) for v in value]
        if any(lo < 0 or hi > 1 for lo, hi in intervals):
            raise ValueError(f"{where}: hues must lie in [0, 1], got {value!r}")
        return [list(iv) for iv in intervals]


@dataclass(frozen=True)
class Choices:
    """A non-empty list drawn from ``options``; ``what`` names one option in messages ("texture family")."""

    options: tuple[str, ...]
    what: str

    def validate(self, value: Any, where: str) -> list[str]:
        if not isinstance(value, (list, tuple)):
            raise ValueError(f"{where}: expected a list of {self.what} names; valid: {list(self.options)}")
        bad = [v for v in value if v not in self.options]
        if bad or not value:
            raise ValueError(f"{where}: unknown {self.what} {bad}; valid: {list(self.options)}")
        return list(value)


@dataclass(frozen=True)
class Names:
    """A list of model element names (checked against the model when sampling); ``what``: "material"."""

    what: str

    def validate(self, value: Any, where: str) -> list[str]:
        if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
            raise ValueError(f"{where}: expected a list of {self.what} names")
        return list(value)


@dataclass(frozen=True)
class Photos:
    """A non-empty list of shipped photograph names (``assets/textures/photos/``); validating loads them."""

    def validate(self, value: Any, where: str) -> list[str]:
        if not isinstance(value, (list, tuple)) or not value or not all(isinstance(v, str) for v in value):
            raise ValueError(f"{where}: expected a non-empty list of photo names; valid: {list(shipped_photos())}")
        try:
            load_shipped_photos(value)
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from None
        return list(value)


@dataclass(frozen=True)
class PhotoFolder:
    """A folder of the user's own PNG/JPEG images; validating reads them (once per process and path)."""

    is_path = True

    def validate(self, value: Any, where: str) -> str:
        if not isinstance(value, str) or not value:
            raise ValueError(f"{where}: expected the path of a folder of PNG/JPEG images, got {value!r}")
        try:
            load_photo_dir(value)
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from None
        return value
