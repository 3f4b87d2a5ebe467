"""``robo-asym export``: a self-contained actor (TorchScript, ONNX optional) with its normalisers and
image settings; no critic, replay or simulator."""

from __future__ import annotations

import dataclasses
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
    return _write_policy(module, agent, cfg, str(ckpt["path"]), cfg.agent.actor, weights, out, fmt, crop,
                         agent.obs_spec.image_shape[0])


def _write_policy(module: torch.nn.Module, agent: Any, cfg: Any, source: str, actor: str, weights: str,
                  out: str | Path, fmt: str, crop: Sequence[int] | None, s: int) -> Path:
    """Trace ``module`` (an ExportedPixelActor of ``agent``'s spec, reading ``s`` x ``s`` images) and write it
    with its metadata."""
    import robo_asym

    spec = agent.obs_spec
    hidden = agent.initial_hidden(1).actor
    example = (
        torch.zeros(1, s, s, 3, dtype=torch.uint8),
        torch.zeros(1, spec.proprio_dim),
        torch.zeros(1, spec.goal_dim),
        torch.zeros(1, spec.action_dim),
        tuple(h.cpu() for h in hidden),
        torch.ones(1, dtype=torch.bool),
    )
    env = cfg.env.replace(randomization=cfg.env.split)
    if env.obs_mode == "percept":  # a composed policy: it sees pixels, and its percept errors are its own
        env = env.replace(obs_mode="pixels", percept_bias_cm=0.0, percept_noise_cm=0.0)
    meta = PolicyMetadata(
        format=FORMAT, task=cfg.task, actor=actor, image_size=s, proprio_dim=spec.proprio_dim,
        goal_dim=spec.goal_dim, action_dim=spec.action_dim,
        hidden=[[list(h.shape[1:]), str(h.dtype).replace("torch.", "")] for h in hidden],
        version=robo_asym.__version__, source_checkpoint=source, weights=weights,
        env=env.to_dict(), crop=None if crop is None else list(crop),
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


#: The actor name a composed policy's metadata records.
MODULAR_ACTOR = "modular"
#: The read-outs a perception module may have (eval/perception_probe.py's READOUTS).
READOUT_KINDS = ("linear", "mlp", "mlp+gripper")


def compose_policy(perception: str | Path, controller: str | Path, out: str | Path, fmt: str = "torchscript",
                   weights: str | None = None, crop: Sequence[int] | None = None) -> Path:
    """Write one deployable pixel policy from a perception module and a percept controller
    (:class:`robo_asym.networks.actors.ModularPixelActor`).

    ``perception`` is an encoder file with its read-out (eval/perception_probe.py --save-encoder, target
    "block"); ``controller`` a ``recurrent-percept`` run (or checkpoint) of the same task and image size,
    ideally trained under percept errors like the module's (--percept-bias-cm/--percept-noise-cm). The policy
    is written as ``robo-asym export`` writes one, so ``robo-asym eval`` and ``robo_asym.Policy`` run it.
    Every mismatch is refused (ValueError naming it) before anything is written."""
    import copy

    from robo_asym.algorithms.config import check_actor_weights
    from robo_asym.deploy.policy import check_crop
    from robo_asym.networks.actors import ExportedPixelActor, ModularPixelActor
    from robo_asym.networks.encoders import ConvEncoder, mlp
    from robo_asym.networks.pretrained import load_encoder_weights, read_encoder

    crop = check_crop(crop)
    if fmt not in EXPORT_FORMATS:
        raise ValueError(f"unknown export format {fmt!r}; valid: {list(EXPORT_FORMATS)}")
    if weights is not None:
        check_actor_weights(weights)
    saved = read_encoder(perception)
    ro = saved.get("readout")
    if not isinstance(ro, dict):
        raise ValueError(f"{perception}: an encoder without its read-out; write it again with "
                         "eval/perception_probe.py --save-encoder (this version saves the read-out too)")
    if ro.get("target") != "block":
        raise ValueError(f"{perception}: its read-out regresses {ro.get('target')!r}; a controller needs the "
                         "block's world position (train the probe with --target block)")
    kind = ro.get("kind")
    if kind not in READOUT_KINDS:
        raise ValueError(f"{perception}: unknown read-out {kind!r}; valid: {list(READOUT_KINDS)}")
    wanted = ["state_dict", "mean", "std"] + (["grip_mean", "grip_std"] if kind == "mlp+gripper" else [])
    wanted += [] if kind == "linear" else ["hidden"]
    missing = [k for k in wanted if k not in ro]
    if missing or any(len(ro[k]) != 3 for k in wanted if k not in ("state_dict", "hidden") and k in ro):
        raise ValueError(f"{perception}: a damaged read-out (missing {missing} or statistics not of length 3)")
    agent, cfg, ckpt = load_agent(controller)
    if cfg.agent.actor != "recurrent-percept":
        raise ValueError(f"{controller}: a controller must be a 'recurrent-percept' run (its actor reads the block's "
                         f"position), not {cfg.agent.actor!r}")
    task = saved["meta"].get("task")
    if task != cfg.task:
        raise ValueError(f"{perception} reads {task!r} frames but the controller {controller} is for {cfg.task!r}")
    percept_dim = agent.obs_spec.percept_dim
    if percept_dim != 3:
        raise ValueError(f"{controller}: its percept has {percept_dim} values; a perception module estimates the "
                         "block's position only (3), so a controller for push or pick_and_place is needed")
    if cfg.env.flicker > 0:
        raise ValueError(f"{controller} was trained with flicker {cfg.env.flicker:g}: its percept went blank with the "
                         "image, which a perception module's estimate never does; compose a controller trained "
                         "without flicker")
    arch = saved["arch"]
    # The policy sees what the module was trained on: its camera, field of view and image size (a percept run
    # renders nothing, so the controller's own image settings never mattered).
    meta = saved["meta"]
    view = {"camera": meta.get("camera", "front"), "camera_fovy": meta.get("camera_fovy"),
            "image_size": int(arch["image_shape"][0])}
    weights = weights or cfg.eval_weights
    policy = agent.policy
    source = policy.actor_weights(weights)
    uses_gripper = kind == "mlp+gripper"
    grip = (torch.tensor(ro["grip_mean"]), torch.tensor(ro["grip_std"])) if uses_gripper else None
    with torch.random.fork_rng(devices=[]):  # no global draw leaks out of the throwaway initialisations
        encoder = ConvEncoder(tuple(arch["image_shape"]), arch["channels"], arch["strides"], arch["feature_dim"],
                              arch["head"])
        width = encoder.feature_dim + (3 if uses_gripper else 0)
        readout = torch.nn.Linear(width, 3) if kind == "linear" else mlp(width, ro["hidden"], 3)
        actor = ModularPixelActor(encoder, readout, uses_gripper, (torch.tensor(ro["mean"]), torch.tensor(ro["std"])),
                                  grip, copy.deepcopy(policy.proprio_norm), copy.deepcopy(policy.percept_norm),
                                  agent.obs_spec.goal_dim, agent.obs_spec.action_dim, core=cfg.agent.core,
                                  rnn_hidden_dim=cfg.agent.rnn_hidden_dim, mlp_hidden=cfg.agent.mlp_hidden)
    load_encoder_weights(encoder, saved)
    try:
        readout.load_state_dict(ro["state_dict"])
    except RuntimeError as exc:
        raise ValueError(f"{perception}: a damaged read-out ({' '.join(str(exc).split())[:200]})") from None
    actor.core.load_state_dict(source.core.state_dict())
    actor.head.load_state_dict(source.head.state_dict())
    module = ExportedPixelActor(actor, copy.deepcopy(policy.proprio_norm), copy.deepcopy(policy.goal_norm))
    module.requires_grad_(False)
    module = module.cpu().eval()
    what = f"{perception} + {ckpt['path']}"
    cfg = dataclasses.replace(cfg, env=cfg.env.replace(**view))
    return _write_policy(module, agent, cfg, what, MODULAR_ACTOR, weights, out, fmt, crop, view["image_size"])
