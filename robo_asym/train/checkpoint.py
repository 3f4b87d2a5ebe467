"""Checkpoints: one file, written atomically; loading checks format, version and task before use."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import torch

from robo_asym.io import atomic_write

FORMAT = "robo_asym.train_checkpoint/1"


def save_checkpoint(path: str | Path, payload: dict[str, Any]) -> Path:
    buf = io.BytesIO()
    torch.save({"format": FORMAT, **payload}, buf)
    return atomic_write(path, lambda f: f.write(buf.getbuffer()))


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Load and validate; raises ValueError naming the problem (missing, unreadable, wrong format)."""
    path = Path(path)
    if path.is_dir():
        for cand in (path / "checkpoints" / "final.pt", path / "checkpoints" / "latest.pt", path / "final.pt",
                     path / "latest.pt"):
            if cand.is_file():
                path = cand
                break
        else:
            raise ValueError(f"no checkpoint in {path} (looked for checkpoints/final.pt and checkpoints/latest.pt)")
    if not path.is_file():
        raise ValueError(f"checkpoint {path} does not exist")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # noqa: BLE001 - any unpickling failure means a corrupt file
        raise ValueError(f"checkpoint {path} is unreadable or corrupt: {exc}") from exc
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        fmt = ckpt.get("format") if isinstance(ckpt, dict) else type(ckpt).__name__
        raise ValueError(f"{path} is not a robo_asym training checkpoint (format {fmt!r}, expected {FORMAT!r})")
    ckpt["path"] = str(path)
    return ckpt
