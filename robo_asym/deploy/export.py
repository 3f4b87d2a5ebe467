"""``robo-asym export``: a self-contained actor (TorchScript, ONNX optional) with its normalisers and
image settings; no critic, replay or simulator."""

from __future__ import annotations

import io
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch

from robo_asym.deploy.policy import FORMAT, METADATA_FILE, PolicyMetadata
from robo_asym.io import atomic_write

EXPORT_FORMATS = ("torchscript", "onnx")


def load_agent(run_or_checkpoint: str | Path, device: str = "cpu") -> tuple[Any, Any, dict[str, Any]]:
    """(agent, TrainConfig, checkpoint dict) from a run directory or a checkpoint file."""
    from robo_asym.algorithms.td3 import AsymmetricAgent
    from robo_asym.config import TrainConfig
    from robo_asym.networks import native_bfloat16
    from robo_asym.specs import ObsSpec
    from robo_asym.train.checkpoint import load_checkpoint

    ckpt = load_checkpoint(run_or_checkpoint)  # refuses newer schemas, migrates older ones
    cfg = TrainConfig.from_dict(ckpt["config"])
    spec = ObsSpec.from_dict(ckpt["obs_spec"])
    agent = AsymmetricAgent(cfg.agent, spec, torch.device(device), torch.Generator().manual_seed(0))
    agent.load_state_dict(ckpt["agent"])
    if cfg.agent.encoder_precision == "bfloat16" and native_bfloat16(agent.device) is False:
        # Emulated bfloat16 is ~10x slower; float32 is also what an export runs.
        print(f"note: {ckpt['path']} trained its conv stacks in bfloat16, which this {agent.device.type} "
              "only emulates; evaluating them in float32 (as the exported policy runs)", file=sys.stderr)
        agent.use_encoder_precision("float32")
    return agent, cfg, ckpt


def export_policy(run_or_checkpoint: str | Path, out: str | Path, fmt: str = "torchscript",
                  weights: str | None = None, crop: Sequence[int] | None = None) -> Path:
    """Write the run's actor; ``weights`` (online or target) defaults to the run's ``eval_weights``;
    ``crop`` (x, y, width, height) is the camera-frame box ``Policy`` takes (default: the centre square)."""
    from robo_asym.algorithms.config import check_actor_weights
    from robo_asym.deploy.policy import check_crop

    crop = check_crop(crop)

    if fmt not in EXPORT_FORMATS:
        raise ValueError(f"unknown export format {fmt!r}; valid: {list(EXPORT_FORMATS)}")
    if weights is not None:
        check_actor_weights(weights)
    agent, cfg, ckpt = load_agent(run_or_checkpoint)
    weights = weights or cfg.eval_weights
    module = agent.actor_for_export(weights)  # raises for the privileged state actor
    spec = agent.obs_spec
    s = spec.image_shape[0]
    hidden = agent.initial_hidden(1).actor
    example = (
        torch.zeros(1, s, s, 3, dtype=torch.uint8),
        torch.zeros(1, spec.proprio_dim),
        torch.zeros(1, spec.goal_dim),
        torch.zeros(1, spec.action_dim),
        tuple(h.cpu() for h in hidden),
        torch.ones(1, dtype=torch.bool),
    )
    import robo_asym

    meta = PolicyMetadata(
        format=FORMAT, task=cfg.task, actor=cfg.agent.actor, image_size=s, proprio_dim=spec.proprio_dim,
        goal_dim=spec.goal_dim, action_dim=spec.action_dim,
        hidden=[[list(h.shape[1:]), str(h.dtype).replace("torch.", "")] for h in hidden],
        version=robo_asym.__version__, source_checkpoint=str(ckpt["path"]), weights=weights,
        env=cfg.env.replace(randomization=cfg.env.split).to_dict(), crop=None if crop is None else list(crop),
    )
    out = Path(out)
    if fmt == "onnx":
        try:
            import onnx  # noqa: F401
        except ImportError as exc:
            raise ValueError("ONNX export needs the onnx package: pip install onnx") from exc
        buf = io.BytesIO()
        torch.onnx.export(module, example, buf, input_names=["image", "proprio", "desired_goal", "prev_action",
                                                             "hidden", "first"], dynamo=False)
        atomic_write(out, lambda f: f.write(buf.getvalue()))
        atomic_write(out.with_suffix(out.suffix + ".json"), lambda f: f.write(meta.to_json().encode()))
        return out
    with torch.no_grad():
        traced = torch.jit.trace(module, example, check_trace=False)
    buf = io.BytesIO()
    torch.jit.save(traced, buf, _extra_files={METADATA_FILE: meta.to_json()})
    return atomic_write(out, lambda f: f.write(buf.getvalue()))
