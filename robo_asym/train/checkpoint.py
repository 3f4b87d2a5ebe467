"""Checkpoints: one file, written atomically, with a schema version and explicit migrations.

Every checkpoint carries ``schema`` (:data:`SCHEMA_VERSION`). Loading one from an older schema
runs the migrations below in order, so every reader (resume, eval, export) sees the current
layout, and nothing else in the package knows about older layouts. A checkpoint from a newer
schema is refused with the versions named.

Schema history:

1. Until 0.1.0's env-config change: the env options (task, image_size, camera, randomization,
   strength, flicker) flat in the training config; no ``schema`` key. Early ones lack
   ``evals`` (in-run evaluations) and ``replay_file`` (the replay was one ``replay.npz``).
2. The env options in ``config["env"]`` (an :class:`~robo_asym.envs.EnvConfig` dict);
   ``evals`` and ``replay_file`` always present.
"""

from __future__ import annotations

import io
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

from robo_asym.io import atomic_write

FORMAT = "robo_asym.train_checkpoint/1"
SCHEMA_VERSION = 2
#: Training-config keys that schema 1 stored flat and schema 2 keeps in ``config["env"]`` (frozen: it
#: describes the old layout, whatever EnvConfig gains later).
_V1_ENV_KEYS = ("task", "image_size", "camera", "randomization", "strength", "flicker")


def migrate_train_config(config: dict[str, Any]) -> dict[str, Any]:
    """A schema-1 training config (flat env options) in the schema-2 layout; others unchanged."""
    if "env" in config:
        return config
    config = dict(config)
    config["env"] = {k: config.pop(k) for k in _V1_ENV_KEYS if k in config}
    return config


def _v1_to_v2(ckpt: dict[str, Any]) -> dict[str, Any]:
    ckpt["config"] = migrate_train_config(ckpt["config"])
    ckpt.setdefault("evals", [])
    if ckpt.get("has_replay") and not ckpt.get("replay_file"):
        ckpt["replay_file"] = "replay.npz"
    ckpt.setdefault("replay_file", None)
    return ckpt


#: schema N -> the function that turns a schema-N checkpoint into schema N + 1.
MIGRATIONS: dict[int, Callable[[dict[str, Any]], dict[str, Any]]] = {1: _v1_to_v2}


def migrate(ckpt: dict[str, Any]) -> dict[str, Any]:
    """Bring a loaded checkpoint dict to :data:`SCHEMA_VERSION` (in place); refuse newer ones."""
    schema = int(ckpt.get("schema", 1))
    if schema > SCHEMA_VERSION:
        raise ValueError(f"checkpoint {ckpt.get('path', '')} has schema {schema}, newer than this robo_asym's "
                         f"{SCHEMA_VERSION}; upgrade robo_asym to read it")
    while schema < SCHEMA_VERSION:
        ckpt = MIGRATIONS[schema](ckpt)
        schema += 1
    ckpt["schema"] = SCHEMA_VERSION
    return ckpt


def save_checkpoint(path: str | Path, payload: dict[str, Any]) -> Path:
    buf = io.BytesIO()
    torch.save({"format": FORMAT, "schema": SCHEMA_VERSION, **payload}, buf)
    return atomic_write(path, lambda f: f.write(buf.getbuffer()))


def find_checkpoint(path: str | Path) -> Path:
    """``path`` itself, or for a run directory its final (else latest) checkpoint."""
    path = Path(path)
    if path.is_dir():
        for cand in (path / "checkpoints" / "final.pt", path / "checkpoints" / "latest.pt", path / "final.pt",
                     path / "latest.pt"):
            if cand.is_file():
                return cand
        raise ValueError(f"no checkpoint in {path} (looked for checkpoints/final.pt and checkpoints/latest.pt)")
    if not path.is_file():
        raise ValueError(f"checkpoint {path} does not exist")
    return path


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Load, validate and migrate; raises ValueError naming the problem (missing, unreadable, wrong format,
    newer schema)."""
    path = find_checkpoint(path)
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # noqa: BLE001 - any unpickling failure means a corrupt file
        raise ValueError(f"checkpoint {path} is unreadable or corrupt: {exc}") from exc
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        fmt = ckpt.get("format") if isinstance(ckpt, dict) else type(ckpt).__name__
        raise ValueError(f"{path} is not a robo_asym training checkpoint (format {fmt!r}, expected {FORMAT!r})")
    ckpt["path"] = str(path)
    return migrate(ckpt)
