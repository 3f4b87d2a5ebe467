"""Pretrained image encoders: a :class:`ConvEncoder`'s weights in a file of their own.

``eval/perception_probe.py --save-encoder FILE`` writes one (:func:`encoder_payload`): the encoder it
trained to read the block's position off randomised camera frames, with what it was trained on and
how well it read the block on each test split. ``robo-asym train --init-encoder FILE`` starts a run's
actor (and its target) from it, so that reinforcement learning begins with an encoder that already
finds the block instead of a random one. The file holds the encoder's architecture, which must equal
the run's actor's (refused, naming what differs, before any env starts), and tensors and plain values
only (read with ``weights_only``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from robo_asym.networks.encoders import ConvEncoder

KIND = "robo_asym.encoder"
FORMAT = 1


#: The fields of an encoder's architecture (:func:`encoder_arch`), in the order they are compared.
ENCODER_ARCH_KEYS = ("image_shape", "channels", "strides", "feature_dim", "head")


def encoder_arch(encoder: ConvEncoder) -> dict[str, Any]:
    """What must match for weights to fit: image shape, conv channels and strides, feature size, head."""
    convs = [m for m in encoder.convs if isinstance(m, torch.nn.Conv2d)]
    return {"image_shape": list(encoder.image_shape), "channels": int(convs[0].out_channels),
            "strides": [int(c.stride[0]) for c in convs], "feature_dim": int(encoder.feature_dim),
            "head": encoder.head}


def encoder_payload(encoder: ConvEncoder, meta: dict[str, Any]) -> dict[str, Any]:
    """What an encoder file holds (``torch.save`` it): ``encoder``'s weights, its architecture, and ``meta``
    (plain values: what it was trained on, how well it read the block)."""
    state = {k: v.detach().to("cpu", torch.float32).clone() for k, v in encoder.state_dict().items()}
    return {"kind": KIND, "format": FORMAT, "arch": encoder_arch(encoder), "state_dict": state, "meta": meta}


def read_encoder(path: str | Path) -> dict[str, Any]:
    """The saved encoder at ``path``; ValueError naming the problem when it is missing or not one."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"{path}: no such file; write one with eval/perception_probe.py --save-encoder {path}")
    try:
        saved = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unreadable file gets the same one-line error
        raise ValueError(f"{path}: not a readable encoder file ({type(exc).__name__}: {exc})") from None
    if not isinstance(saved, dict) or saved.get("kind") != KIND:
        raise ValueError(f"{path}: not an encoder file (a run's checkpoint is not one; `robo-asym train --init-actor "
                         "RUN_DIR` starts a run's whole actor from another run)")
    if saved.get("format") != FORMAT:
        raise ValueError(f"{path}: encoder file format {saved.get('format')!r}; this version reads {FORMAT}")
    for key, kind in (("arch", dict), ("state_dict", dict), ("meta", dict)):
        if not isinstance(saved.get(key), kind):
            raise ValueError(f"{path}: a damaged encoder file: its {key!r} is {type(saved.get(key)).__name__}, "
                             f"not a {kind.__name__}")
    missing = [k for k in ENCODER_ARCH_KEYS if k not in saved["arch"]]
    if missing:
        raise ValueError(f"{path}: a damaged encoder file: its architecture lacks {missing}")
    _check_weights_fit(path, saved)
    return saved


def _check_weights_fit(path: str | Path, saved: dict[str, Any]) -> None:
    """Load the file's weights into a throwaway encoder of its own architecture, so that a file whose tensors
    do not match it is refused when it is read, not after a run has started (no global RNG draw survives)."""
    a = saved["arch"]
    try:
        with torch.random.fork_rng(devices=[]):
            probe = ConvEncoder(tuple(a["image_shape"]), a["channels"], a["strides"], a["feature_dim"], a["head"])
        probe.load_state_dict(saved["state_dict"])
    except (RuntimeError, ValueError, TypeError) as exc:
        said = " ".join(str(exc).split())[:300] or type(exc).__name__
        raise ValueError(f"{path}: a damaged encoder file: its weights do not fit its own architecture ({said})") \
            from None


def arch_differences(mine: dict[str, Any], saved: dict[str, Any]) -> list[str]:
    """The fields of an architecture (:func:`encoder_arch`'s keys) on which ``saved``'s differs from ``mine``,
    as ``"name: mine vs file"``; empty when the weights fit."""
    return [f"{k}: {v} vs {saved['arch'].get(k)}" for k, v in mine.items() if v != saved["arch"].get(k)]


def arch_mismatch(encoder: ConvEncoder, saved: dict[str, Any]) -> str:
    """:func:`arch_differences` of ``encoder``, joined; ``""`` when the weights fit."""
    return "; ".join(arch_differences(encoder_arch(encoder), saved))


def load_encoder_weights(encoder: ConvEncoder, saved: dict[str, Any]) -> None:
    """Copy ``saved``'s weights into ``encoder`` (checked with :func:`arch_mismatch` first)."""
    diff = arch_mismatch(encoder, saved)
    if diff:
        raise ValueError(f"the saved encoder does not fit this actor's (this run vs file): {diff}")
    encoder.load_state_dict(saved["state_dict"])
