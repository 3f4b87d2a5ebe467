"""Randomisation splits: named, data-defined parameter ranges (``assets/splits/splits.json``).

A split maps group -> parameter -> value. Numeric ranges are magnitudes ``[lo, hi]``: a value
``m ~ U(lo, hi) * strength`` is applied as a signed offset, a random-direction offset, a
random-axis rotation or a factor ``exp(+-m)``, as the group declares for that parameter
(:class:`~robo_asym.randomisation.params.Range`; one module per group under ``groups/``).
The shipped splits are always registered first; users add their own with :func:`register_split` or
:func:`load_splits` (additive: a taken name must come with the same spec) and remove them with
:func:`unregister_split`.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from robo_asym.randomisation.registry import GROUPS, get_group

SPLITS_FILE = Path(__file__).resolve().parents[2] / "assets" / "splits" / "splits.json"


@dataclass(frozen=True)
class Split:
    """A validated randomisation split. ``groups`` holds only the groups it randomises."""

    name: str
    groups: Mapping[str, Mapping[str, Any]]
    description: str = ""
    source: str = field(default="", compare=False)

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "description": self.description, "groups": json.loads(json.dumps(self.groups))}


def _resolve_paths(group: str, params: Any, base_dir: Path | None) -> Any:
    """``params`` with each relative path parameter (a kind with ``is_path``) made absolute against ``base_dir``."""
    if base_dir is None or not isinstance(params, Mapping):
        return params
    out = dict(params)
    for key, kind in get_group(group).params.items():
        value = out.get(key)
        if getattr(kind, "is_path", False) and isinstance(value, str) and value:
            path = Path(value).expanduser()
            out[key] = str(path if path.is_absolute() else (base_dir / path).resolve())
    return out


def validate_split(name: str, spec: Mapping[str, Any], source: str = "", base_dir: Path | None = None) -> Split:
    """Check a split's groups and parameters; raises ValueError naming the problem and valid choices.

    Each group's entry is checked against that group's declared parameters
    (:meth:`~robo_asym.randomisation.group.RandomisationGroup.validate`). Relative path parameters
    (``texture.photo_dir``) are resolved against ``base_dir`` when given (a splits file's folder), else
    against the working directory when used.
    """
    if not isinstance(spec, Mapping) or not isinstance(spec.get("groups"), Mapping):
        raise ValueError(f"split {name!r}: expected a mapping with a 'groups' mapping (group -> parameters)")
    groups: dict[str, dict[str, Any]] = {}
    for group, params in dict(spec["groups"]).items():
        if group not in GROUPS:
            raise ValueError(f"split {name!r}: unknown group {group!r}; valid groups: {list(GROUPS)}")
        groups[group] = get_group(group).validate(_resolve_paths(group, params, base_dir), split=name)
    return Split(name=name, groups=groups, description=str(spec.get("description", "")), source=source)


#: Every registered split, the shipped ones (:data:`SPLITS_FILE`) first.
_REGISTRY: dict[str, Split] = {}
#: The shipped splits (loaded on the first registry call, before anything a user adds).
_SHIPPED: dict[str, Split] = {}


def _read_splits_file(path: Path) -> dict[str, Split]:
    """Every split in a JSON file, validated (errors name the file, the split, the group and the key)."""
    try:
        raw = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"cannot read splits file {path}: {exc}") from exc
    if not isinstance(raw, dict):
        raise ValueError(f"splits file {path}: expected a JSON object (split name -> spec), got {type(raw).__name__}")
    out: dict[str, Split] = {}
    for name, spec in raw.items():
        if name.startswith("_"):
            continue
        try:
            out[name] = validate_split(name, spec, str(path), base_dir=path.resolve().parent)
        except ValueError as exc:
            raise ValueError(f"splits file {path}: {exc}") from None
    return out


def _ensure_shipped() -> None:
    if not _SHIPPED:
        shipped = _read_splits_file(SPLITS_FILE)
        _SHIPPED.update(shipped)
        _REGISTRY.update(shipped)


def _add(new: Mapping[str, Split]) -> None:
    """Register ``new`` (all or nothing): a name already taken must come with the same spec."""
    _ensure_shipped()
    for name, split in new.items():
        old = _REGISTRY.get(name)
        if name in _SHIPPED and split != _SHIPPED[name]:
            raise ValueError(f"split {name!r} is a shipped split ({SPLITS_FILE.name}) and cannot be redefined "
                             f"(from {split.source}); choose another name")
        if old is not None and split != old:
            raise ValueError(f"split {name!r} is already registered (from {old.source}) with a different spec; "
                             f"unregister_split({name!r}) first or choose another name")
    for name, split in new.items():
        _REGISTRY.setdefault(name, split)


def load_splits(path: str | Path) -> dict[str, Split]:
    """Read and validate every split in a JSON file and add them to the registry (next to the shipped ones).

    Loading the same file again is a no-op; a name registered before with a different spec, or a shipped
    split's name with a different spec, raises ValueError naming it, and then nothing from the file is added.
    Relative ``photo_dir`` paths resolve against the file's folder.
    """
    out = _read_splits_file(Path(path))
    _add(out)
    return out


def register_split(name: str, spec: Mapping[str, Any]) -> Split:
    """Add a split from a dict of the same form as the JSON file's entries (the same rules as :func:`load_splits`)."""
    split = validate_split(name, spec, "register_split")
    _add({name: split})
    return _REGISTRY[name]


def unregister_split(name: str) -> None:
    """Remove a split added with :func:`register_split` or :func:`load_splits` (the shipped ones stay)."""
    _ensure_shipped()
    if name in _SHIPPED:
        raise ValueError(f"{name!r} is a shipped split and cannot be removed")
    if name not in _REGISTRY:
        raise ValueError(f"unknown randomisation split {name!r}; valid: {sorted(_REGISTRY)}")
    del _REGISTRY[name]


def shipped_splits() -> list[str]:
    """The names of the splits in :data:`SPLITS_FILE`, in file order."""
    _ensure_shipped()
    return list(_SHIPPED)


def available_splits() -> list[str]:
    """Every registered split's name, sorted."""
    _ensure_shipped()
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
