"""Randomisation splits: named, data-defined parameter ranges (``assets/splits/splits.json``).

A split maps group -> parameter -> range. Numeric ranges are magnitudes ``[lo, hi]``: a value
``m ~ U(lo, hi) * strength`` is applied as a signed offset, a random-direction offset, a
random-axis rotation or, for the keys in :data:`LOG_SCALE_KEYS`, a factor ``exp(+-m)``.
Users add their own splits with :func:`register_split` or :func:`load_splits`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

SPLITS_FILE = Path(__file__).resolve().parents[2] / "assets" / "splits" / "splits.json"

TEXTURE_FAMILIES: tuple[str, ...] = ("solid", "checker", "gradient", "noise", "stripes")
TEXTURE_SLOTS: dict[str, str] = {
    "table": "tex_table",
    "floor": "tex_floor",
    "object": "tex_object",
    "skybox": "tex_skybox",
    "robot_arm": "tex_robot_arm",
    "robot_body": "tex_robot_body",
}

#: group -> parameter -> kind ("range": [lo, hi] magnitudes; "int_range"; "families"; "slots";
#: "hues": list of [lo, hi] intervals in [0, 1]; "unit_range": [lo, hi] in [0, 1]; "names").
GROUP_SCHEMA: dict[str, dict[str, str]] = {
    "texture": {
        "slots": "slots",
        "families": "families",
        "hues": "hues",
        "saturation": "unit_range",
        "value": "unit_range",
    },
    "colour": {
        "materials": "names",
        "hues": "hues",
        "saturation": "unit_range",
        "value": "unit_range",
        "amount": "unit_range",
    },
    "lighting": {
        "active": "int_range",
        "position": "range",
        "direction_deg": "range",
        "diffuse": "range",
        "ambient": "range",
        "specular": "range",
    },
    "camera": {"position": "range", "rotation_deg": "range", "fovy_deg": "range"},
    "dynamics": {"object_mass": "range", "friction": "range", "damping": "range", "action_gain": "range"},
    "noise": {"gaussian_std": "range", "brightness": "range", "contrast": "range", "colour": "range"},
}
GROUPS: tuple[str, ...] = tuple(GROUP_SCHEMA)
LOG_SCALE_KEYS: frozenset[tuple[str, str]] = frozenset(
    {
        ("lighting", "diffuse"),
        ("lighting", "ambient"),
        ("lighting", "specular"),
        ("dynamics", "object_mass"),
        ("dynamics", "friction"),
        ("dynamics", "damping"),
        ("dynamics", "action_gain"),
        ("noise", "contrast"),
        ("noise", "colour"),
    }
)


@dataclass(frozen=True)
class Split:
    """A validated randomisation split. ``groups`` holds only the groups it randomises."""

    name: str
    groups: Mapping[str, Mapping[str, Any]]
    description: str = ""
    source: str = field(default="", compare=False)

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "description": self.description, "groups": json.loads(json.dumps(self.groups))}


def _pair(value: Any, where: str) -> tuple[float, float]:
    if not (isinstance(value, (list, tuple)) and len(value) == 2):
        raise ValueError(f"{where}: expected [lo, hi], got {value!r}")
    lo, hi = float(value[0]), float(value[1])
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
        raise ValueError(f"{where}: need finite lo <= hi, got {value!r}")
    return lo, hi


def validate_split(name: str, spec: Mapping[str, Any], source: str = "") -> Split:
    """Check a split's groups and parameters; raises ValueError naming the problem and valid choices."""
    if not isinstance(spec, Mapping) or "groups" not in spec:
        raise ValueError(f"split {name!r}: expected a mapping with a 'groups' entry")
    groups: dict[str, dict[str, Any]] = {}
    for group, params in dict(spec["groups"]).items():
        if group not in GROUP_SCHEMA:
            raise ValueError(f"split {name!r}: unknown group {group!r}; valid groups: {list(GROUPS)}")
        schema = GROUP_SCHEMA[group]
        unknown = set(params) - set(schema)
        if unknown:
            raise ValueError(
                f"split {name!r}, group {group!r}: unknown parameter(s) {sorted(unknown)}; valid: {sorted(schema)}"
            )
        missing = set(schema) - set(params)
        if missing:
            raise ValueError(f"split {name!r}, group {group!r}: missing parameter(s) {sorted(missing)}")
        clean: dict[str, Any] = {}
        for key, kind in schema.items():
            where = f"split {name!r}, {group}.{key}"
            value = params[key]
            if kind == "range":
                lo, hi = _pair(value, where)
                if lo < 0:
                    raise ValueError(f"{where}: magnitudes must be >= 0, got {value!r}")
                clean[key] = [lo, hi]
            elif kind == "unit_range":
                lo, hi = _pair(value, where)
                if lo < 0 or hi > 1:
                    raise ValueError(f"{where}: must lie in [0, 1], got {value!r}")
                clean[key] = [lo, hi]
            elif kind == "int_range":
                lo, hi = _pair(value, where)
                if lo < 1 or lo != int(lo) or hi != int(hi):
                    raise ValueError(f"{where}: need whole numbers >= 1, got {value!r}")
                clean[key] = [int(lo), int(hi)]
            elif kind == "hues":
                if not isinstance(value, (list, tuple)) or not value:
                    raise ValueError(f"{where}: expected a non-empty list of [lo, hi] hue intervals")
                ivs = [_pair(v, where) for v in value]
                if any(lo < 0 or hi > 1 for lo, hi in ivs):
                    raise ValueError(f"{where}: hues must lie in [0, 1], got {value!r}")
                clean[key] = [list(iv) for iv in ivs]
            elif kind == "families":
                bad = [f for f in value if f not in TEXTURE_FAMILIES]
                if bad or not value:
                    raise ValueError(f"{where}: unknown texture family {bad}; valid: {list(TEXTURE_FAMILIES)}")
                clean[key] = list(value)
            elif kind == "slots":
                bad = [s for s in value if s not in TEXTURE_SLOTS]
                if bad or not value:
                    raise ValueError(f"{where}: unknown texture slot {bad}; valid: {list(TEXTURE_SLOTS)}")
                clean[key] = list(value)
            elif kind == "names":
                if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
                    raise ValueError(f"{where}: expected a list of material names")
                clean[key] = list(value)
        groups[group] = clean
    return Split(name=name, groups=groups, description=str(spec.get("description", "")), source=source)


_REGISTRY: dict[str, Split] = {}


def load_splits(path: str | Path) -> dict[str, Split]:
    """Read and validate every split in a JSON file and add them to the registry."""
    path = Path(path)
    try:
        raw = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"cannot read splits file {path}: {exc}") from exc
    out = {name: validate_split(name, spec, str(path)) for name, spec in raw.items() if not name.startswith("_")}
    _REGISTRY.update(out)
    return out


def register_split(name: str, spec: Mapping[str, Any]) -> Split:
    """Add (or replace) a split from a dict of the same form as the JSON file's entries."""
    split = validate_split(name, spec, "register_split")
    _REGISTRY[name] = split
    return split


def available_splits() -> list[str]:
    if not _REGISTRY:
        load_splits(SPLITS_FILE)
    return sorted(_REGISTRY)


def get_split(split: str | Split | Mapping[str, Any]) -> Split:
    """A split by name, or a :class:`Split`, or a dict spec (validated)."""
    if isinstance(split, Split):
        return split
    if isinstance(split, Mapping):
        return validate_split(str(split.get("name", "custom")), split, "dict")
    names = available_splits()
    if split not in _REGISTRY:
        raise ValueError(f"unknown randomisation split {split!r}; valid: {names}")
    return _REGISTRY[split]


def differing_groups(base: str | Split, donor: str | Split) -> list[str]:
    """The groups (in :data:`GROUPS` order) that ``donor`` randomises differently from ``base``."""
    b, d = get_split(base), get_split(donor)
    return [g for g in GROUPS if b.groups.get(g) != d.groups.get(g)]


def swap_groups(base: str | Split, donor: str | Split, groups: list[str] | tuple[str, ...]) -> Split:
    """``base`` with the named groups taken from ``donor`` (a group ``donor`` leaves alone is dropped).

    The attribution question "which of heldout's changes breaks transfer?" is answered by
    evaluating ``swap_groups("train", "heldout", [g])`` for each of ``differing_groups``.
    """
    b, d = get_split(base), get_split(donor)
    bad = [g for g in groups if g not in GROUPS]
    if bad or not groups:
        raise ValueError(f"unknown randomisation group(s) {bad or list(groups)}; valid: {list(GROUPS)}")
    swapped = {g: p for g, p in b.groups.items() if g not in groups}
    swapped.update({g: d.groups[g] for g in groups if g in d.groups})
    name = f"{b.name}+{d.name}:{'+'.join(groups)}"
    return Split(name=name, groups={g: swapped[g] for g in GROUPS if g in swapped},
                 description=f"{b.name} with {', '.join(groups)} from {d.name}", source="swap_groups")
