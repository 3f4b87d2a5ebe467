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

from robo_asym.deploy.policy import DEPTH_FORMAT, FORMAT, METADATA_FILE, PolicyMetadata
from robo_asym.io import atomic_write
from robo_asym.specs import depth_encoding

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
    ``crop`` (x, y, width, height) is the camera-frame box ``Policy`` takes (default: the centre square).
    A run trained on a perception module's estimates (``percept_module``) is written composed with that
    module (:func:`compose_policy`): the pixel policy it was evaluated as."""
    from robo_asym.algorithms.config import check_actor_weights
    from robo_asym.deploy.policy import check_crop

    crop = check_crop(crop)

    if fmt not in EXPORT_FORMATS:
        raise ValueError(f"unknown export format {fmt!r}; valid: {list(EXPORT_FORMATS)}")
    if weights is not None:
        check_actor_weights(weights)
    agent, cfg, ckpt = load_agent(run_or_checkpoint)
    if cfg.percept_module:  # a controller trained on a module's estimates ships composed with that module
        return compose_policy(cfg.percept_module, run_or_checkpoint, out, fmt, weights, crop)
    weights = weights or cfg.eval_weights
    module = agent.actor_for_export(weights)  # raises for the privileged state actor
    return _write_policy(module, agent, cfg, str(ckpt["path"]), cfg.agent.actor, weights, out, fmt, crop,
                         agent.obs_spec.image_shape[0])


def onnx_names(n_hidden: int) -> tuple[list[str], list[str]]:
    """An ONNX policy's input and output names, in the graph's order, for an actor with ``n_hidden`` state tensors
    (the metadata's ``hidden`` list: 1 for a GRU, 2 for an LSTM's h and c or a frame-stack actor's uint8 frame and
    float proprio buffers): inputs ``image`` (1, S, S, 3) uint8 at the training size, ``proprio``,
    ``desired_goal``, ``prev_action``, ``hidden_0``.. (each (1, *shape), zeros at the start) and ``first`` (bool
    (1,), True at an episode's first step); outputs ``action`` and ``hidden_out_0``.., the state to feed back as
    ``hidden_i`` at the next step."""
    hidden = [f"hidden_{i}" for i in range(n_hidden)]
    return (["image", "proprio", "desired_goal", "prev_action", *hidden, "first"],
            ["action", *(f"hidden_out_{i}" for i in range(n_hidden))])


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
    depth = env.image_kind == "depth" and env.obs_mode == "pixels"
    meta = PolicyMetadata(
        format=DEPTH_FORMAT if depth else FORMAT, task=cfg.task, actor=actor, image_size=s,
        proprio_dim=spec.proprio_dim,
        goal_dim=spec.goal_dim, action_dim=spec.action_dim,
        hidden=[[list(h.shape[1:]), str(h.dtype).replace("torch.", "")] for h in hidden],
        version=robo_asym.__version__, source_checkpoint=source, weights=weights,
        env=env.to_dict(), crop=None if crop is None else list(crop),
        resize_interpolation="nearest" if depth else "area", depth=depth_encoding(env.camera) if depth else None,
    )
    out = Path(out)
    if fmt == "onnx":
        try:
            import onnx  # noqa: F401
        except ImportError as exc:
            raise ValueError("ONNX export needs the onnx package: pip install onnx (or this package's onnx extra: "
                             "pip install -e '.[onnx]')") from exc
        buf = io.BytesIO()
        names = onnx_names(len(hidden))
        torch.onnx.export(module, example, buf, input_names=names[0], output_names=names[1], dynamo=False)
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
#: The read-outs a perception module may have (those of eval/perception_probe.py's READOUTS that it can save).
READOUT_KINDS = ("linear", "mlp", "mlp+gripper", "keypoint")
#: What a module's read-out may regress (eval/perception_probe.py's TARGETS): the block's world position, or its
#: offset from the gripper, to which the gripper's known position is added back.
READOUT_TARGETS = ("block", "block-gripper")


@dataclasses.dataclass
class PerceptionModule:
    """A perception module's parts, loaded (:func:`load_perception`): what :class:`ModularPixelActor` takes
    from it, and what a controller trained on its estimates (``robo-asym train --percept-module``) reads."""

    encoder: torch.nn.Module
    readout: torch.nn.Module
    uses_gripper: bool
    estimate_stats: tuple[torch.Tensor, torch.Tensor]
    gripper_stats: tuple[torch.Tensor, torch.Tensor] | None
    task: str
    view: dict[str, Any]  # camera, camera_fovy, image_kind, image_size: the world the module reads
    sha256: str | None = None  # of the file it was loaded from (load_perception)
    relative: bool = False  # the read-out regresses the block's offset from the gripper (target "block-gripper")

    def estimate(self, images: Any, gripper: Any) -> Any:
        """The block's estimated world position, float32 ``(K, 3)``, from uint8 frames ``(K, H, W, 3)`` and
        the gripper's world positions ``(K, 3)``: the computation of :meth:`ModularPixelActor.estimate`, which
        reads the gripper's position back from the normalised proprio (the same to rounding within the
        normaliser's clip of +-5 sigma, tens of cm around the gripper's positions in training)."""
        import numpy as np

        from robo_asym.networks.keypoints import KeypointReadout

        with torch.inference_mode():
            g = torch.as_tensor(np.asarray(gripper, dtype=np.float32))
            if isinstance(self.readout, KeypointReadout):
                maps = self.encoder.feature_maps(torch.as_tensor(np.ascontiguousarray(images)))
                return self.readout(maps, g).numpy().astype(np.float32)
            x = self.encoder(torch.as_tensor(np.ascontiguousarray(images)))
            if self.uses_gripper:
                mean, std = self.gripper_stats
                x = torch.cat([x, (g - mean.float()) / std.float()], dim=-1)
            out = self.readout(x) * self.estimate_stats[1].float() + self.estimate_stats[0].float()
            if self.relative:
                out = out + g
        return out.numpy().astype(np.float32)

    def with_percept(self, obs: dict[str, Any]) -> dict[str, Any]:
        """A batch of pixel observations (key -> ``(K, ...)``) with ``percept`` set to this module's estimate
        of the block, read off ``image`` and the gripper's position in ``proprio``; the other keys unchanged."""
        from robo_asym.specs import IMAGE, PERCEPT, PROPRIO, PROPRIO_LAYOUT

        lo, hi = PROPRIO_LAYOUT["grip_pos"]
        return {**obs, PERCEPT: self.estimate(obs[IMAGE], obs[PROPRIO][:, lo:hi])}


def _perception_from_encoder_file(perception: str | Path) -> PerceptionModule:
    """The module in an encoder file with its read-out (eval/perception_probe.py --save-encoder)."""
    from robo_asym.networks.encoders import ConvEncoder, mlp
    from robo_asym.networks.pretrained import load_encoder_weights, read_encoder

    saved = read_encoder(perception)
    ro = saved.get("readout")
    if not isinstance(ro, dict):
        raise ValueError(f"{perception}: an encoder without its read-out; write it again with "
                         "eval/perception_probe.py --save-encoder (this version saves the read-out too)")
    if ro.get("target") not in READOUT_TARGETS:
        raise ValueError(f"{perception}: its read-out regresses {ro.get('target')!r}; valid: {list(READOUT_TARGETS)} "
                         "(eval/perception_probe.py --target)")
    kind = ro.get("kind")
    if kind not in READOUT_KINDS:
        raise ValueError(f"{perception}: unknown read-out {kind!r}; valid: {list(READOUT_KINDS)}")
    if kind == "keypoint":
        return _keypoint_module(perception, saved, ro)
    wanted = ["state_dict", "mean", "std"] + (["grip_mean", "grip_std"] if kind == "mlp+gripper" else [])
    wanted += [] if kind == "linear" else ["hidden"]
    missing = [k for k in wanted if k not in ro]
    if missing or any(len(ro[k]) != 3 for k in wanted if k not in ("state_dict", "hidden") and k in ro):
        raise ValueError(f"{perception}: a damaged read-out (missing {missing} or statistics not of length 3)")
    arch, meta = saved["arch"], saved["meta"]
    uses_gripper = kind == "mlp+gripper"
    with torch.random.fork_rng(devices=[]):  # no global draw leaks out of the throwaway initialisations
        encoder = ConvEncoder(tuple(arch["image_shape"]), arch["channels"], arch["strides"], arch["feature_dim"],
                              arch["head"])
        width = encoder.feature_dim + (3 if uses_gripper else 0)
        readout = torch.nn.Linear(width, 3) if kind == "linear" else mlp(width, ro["hidden"], 3)
    load_encoder_weights(encoder, saved)
    try:
        readout.load_state_dict(ro["state_dict"])
    except RuntimeError as exc:
        raise ValueError(f"{perception}: a damaged read-out ({' '.join(str(exc).split())[:200]})") from None
    view = _module_view(meta, arch["image_shape"][0])
    grip = (torch.tensor(ro["grip_mean"]), torch.tensor(ro["grip_std"])) if uses_gripper else None
    return PerceptionModule(encoder, readout, uses_gripper, (torch.tensor(ro["mean"]), torch.tensor(ro["std"])), grip,
                            meta.get("task"), view, relative=ro["target"] == "block-gripper")


def _module_view(seen: dict[str, Any], size: int) -> dict[str, Any]:
    """The world a module reads: the camera, field of view, image kind and size it was trained on, from an
    encoder file's meta or a composed policy's training env (``seen``, defaults where a key is absent). The policy
    sees through them (a percept run renders nothing, so the controller's own image settings never mattered)."""
    return {"camera": seen.get("camera", "front"), "camera_fovy": seen.get("camera_fovy"),
            "image_kind": seen.get("image_kind", "rgb"), "image_size": int(size)}


def _keypoint_module(perception: str | Path, saved: dict[str, Any], ro: dict[str, Any]) -> PerceptionModule:
    """A module with the keypoint read-out (robo_asym.networks.keypoints) from its encoder file."""
    from robo_asym.geometry import CameraGeometry
    from robo_asym.networks.encoders import ConvEncoder
    from robo_asym.networks.keypoints import KeypointReadout
    from robo_asym.networks.pretrained import load_encoder_weights

    missing = [k for k in ("state_dict", "camera", "rest_z") if k not in ro]
    if missing:
        raise ValueError(f"{perception}: a damaged keypoint read-out (missing {missing})")
    if ro["target"] != "block":
        raise ValueError(f"{perception}: a keypoint read-out places the block itself (target 'block'), "
                         f"not {ro['target']!r}")
    arch, meta = saved["arch"], saved["meta"]
    try:
        with torch.random.fork_rng(devices=[]):
            encoder = ConvEncoder(tuple(arch["image_shape"]), arch["channels"], arch["strides"], arch["feature_dim"],
                                  arch["head"])
            readout = KeypointReadout(arch["channels"], int(arch["image_shape"][0]), arch["strides"],
                                      CameraGeometry.from_dict(ro["camera"]), float(ro["rest_z"]))
        said = {k: v.clone() for k, v in readout.state_dict().items() if k != "head.weight" and k != "head.bias"}
        readout.load_state_dict(ro["state_dict"])
    except (RuntimeError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{perception}: a damaged keypoint read-out ({' '.join(str(exc).split())[:200]})") from None
    differ = [k for k, v in readout.state_dict().items() if k in said and not torch.allclose(v, said[k], atol=1e-6)]
    if differ:
        raise ValueError(f"{perception}: a damaged keypoint read-out (its weights' calibration {differ} is not the "
                         "camera and resting height it names)")
    load_encoder_weights(encoder, saved)
    return PerceptionModule(encoder, readout, False, (torch.zeros(3), torch.ones(3)), None, meta.get("task"),
                            _module_view(meta, arch["image_shape"][0]))


def _layers(sd: dict[str, torch.Tensor], prefix: str) -> list[torch.Tensor]:
    """The weights of the mlp (or the one Linear) under ``prefix`` in a state dict, in order."""
    w = {k[len(prefix):]: v for k, v in sd.items() if k.startswith(prefix) and k.endswith("weight")}
    if "weight" in w:
        return [w["weight"]]
    return [w[k] for k in sorted(w, key=lambda k: int(k.split(".")[0]))]


def perception_from_policy(path: str | Path) -> PerceptionModule:
    """The perception module of a composed policy file (``robo-asym export --perception``), to reuse with
    another controller. Its encoder and read-out are rebuilt from the file's weights: the architecture is read
    off their shapes, the conv strides by trying each that fits them. They are kept only if they give the
    file's own features and estimates on seeded random images; otherwise ValueError."""
    import itertools

    from robo_asym.deploy.policy import Policy
    from robo_asym.networks.encoders import ConvEncoder, conv_output_hw, mlp

    policy = Policy.load(path)  # refuses what is not an exported policy
    meta = policy.meta
    if meta.actor != MODULAR_ACTOR:
        raise ValueError(f"{path}: a {meta.actor!r} policy; only a composed policy (actor {MODULAR_ACTOR!r}, "
                         "written by robo-asym export --perception) holds a perception module")
    sd = dict(policy.module.state_dict())

    def under(prefix: str) -> dict[str, torch.Tensor]:
        return {k[len(prefix):]: v for k, v in sd.items() if k.startswith(prefix)}

    if "actor.readout.cam_rotation" in sd:
        return _keypoint_from_policy(path, policy, under("actor.encoder."), under("actor.readout."))
    enc = under("actor.encoder.")
    try:
        convs, readout_w = _layers(sd, "actor.encoder.convs."), _layers(sd, "actor.readout.")
        channels, (feature_dim, conv_out) = int(convs[0].shape[0]), enc["trunk.0.weight"].shape
        stats = [sd[f"actor.{k}"].clone() for k in ("est_mean", "est_std", "grip_mean", "grip_std")]
    except (KeyError, IndexError) as exc:
        raise ValueError(f"{path}: a composed policy without the perception weights this version reads "
                         f"(no {exc})") from None
    head = "spatial-softmax" if "keypoints.log_temperature" in enc else "flatten"
    width, s = int(readout_w[0].shape[1]), int(meta.image_size)
    uses_gripper = width == feature_dim + 3
    g = torch.Generator().manual_seed(0)
    images = torch.randint(0, 256, (3, 1, s, s, 3), generator=g, dtype=torch.uint8)
    gripper = torch.randn(3, 1, 3, generator=g)

    def read(encoder: Any, readout: Any) -> tuple[torch.Tensor, torch.Tensor]:
        with torch.no_grad():
            z = encoder(images)
            return z, readout(torch.cat([z, gripper], -1) if uses_gripper else z)

    want_z, want_b = read(policy.module.actor.encoder, policy.module.actor.readout)
    with torch.random.fork_rng(devices=[]):  # no global draw leaks out of the throwaway initialisations
        readout = torch.nn.Linear(width, 3) if len(readout_w) == 1 else \
            mlp(width, [int(w.shape[0]) for w in readout_w[:-1]], 3)
    try:
        readout.load_state_dict(under("actor.readout."))
    except RuntimeError as exc:
        raise ValueError(f"{path}: a read-out this version cannot rebuild ({' '.join(str(exc).split())[:200]})") \
            from None
    closest = None
    for strides in itertools.product((2, 1), repeat=len(convs)):
        try:
            h, w = conv_output_hw((s, s), strides)
        except ValueError:
            continue
        if head == "flatten" and channels * h * w != conv_out:
            continue
        with torch.random.fork_rng(devices=[]):
            encoder = ConvEncoder((s, s, 3), channels, strides, int(feature_dim), head)
        mine = encoder.state_dict()  # a spatial-softmax grid is not saved; the file's copy is left out
        try:
            encoder.load_state_dict({k: v for k, v in enc.items() if k in mine})
        except RuntimeError:
            continue
        z, b = read(encoder, readout)
        diff = max(float((z - want_z).abs().max()), float((b - want_b).abs().max()))
        if diff <= 1e-5:
            relative = bool(sd.get("actor.est_relative", torch.tensor(0.0)).item())  # absent before it existed
            return PerceptionModule(encoder.requires_grad_(False).eval(), readout.requires_grad_(False).eval(),
                                    uses_gripper, (stats[0], stats[1]), (stats[2], stats[3]) if uses_gripper else None,
                                    meta.task, _module_view(meta.env or {}, s), relative=relative)
        closest = diff if closest is None else min(closest, diff)
    said = "no conv strides fit its weights" if closest is None else f"largest difference {closest:.3g}"
    raise ValueError(f"{path}: its perception weights could not be rebuilt into a module that reads images as the "
                     f"file does ({said}); compose from the encoder file instead")


def _keypoint_from_policy(path: str | Path, policy: Any, enc: dict[str, torch.Tensor],
                          ro: dict[str, torch.Tensor]) -> PerceptionModule:
    """:func:`perception_from_policy` for a keypoint read-out: the conv stack and the read-out with the file's
    calibration. Every conv weight is loaded by name (strictly); the strides, which no weight records, are those
    whose placed blocks (through the file's own read-out, on the rebuilt stack's maps of seeded images) are the
    file's: they fix the cells the keypoints are read at, so a wrong guess places the block elsewhere. (The file's
    conv stack is not called on its own: a traced keypoint policy keeps it inside the actor's graph.)"""
    import itertools
    import math

    from robo_asym.geometry import CameraGeometry
    from robo_asym.networks.encoders import ConvEncoder, conv_output_hw
    from robo_asym.networks.keypoints import KeypointReadout

    meta, s = policy.meta, int(policy.meta.image_size)
    try:
        convs = _layers(enc, "convs.")
        channels, feature_dim = int(convs[0].shape[0]), int(enc["trunk.0.weight"].shape[0])
        camera = CameraGeometry(ro["cam_position"].double().numpy(), ro["cam_rotation"].double().numpy(),
                                math.degrees(2 * math.atan(0.5 * s / float(ro["cam_focal"]))), s)
        rest_z = float(ro["rest_z"])
    except (KeyError, IndexError, ValueError) as exc:
        raise ValueError(f"{path}: a composed policy without the keypoint weights this version reads "
                         f"({' '.join(str(exc).split())[:200]})") from None
    head = "spatial-softmax" if "keypoints.log_temperature" in enc else "flatten"
    g = torch.Generator().manual_seed(0)
    images = torch.randint(0, 256, (3, s, s, 3), generator=g, dtype=torch.uint8)
    gripper = torch.tensor([1.3, 0.75, 0.45]) + 0.1 * torch.randn(3, 3, generator=g)
    closest = None
    for strides in itertools.product((2, 1), repeat=len(convs)):
        try:
            conv_output_hw((s, s), strides)
            with torch.random.fork_rng(devices=[]):  # no global draw leaks out of the throwaway initialisations
                encoder = ConvEncoder((s, s, 3), channels, strides, feature_dim, head)
                readout = KeypointReadout(channels, s, strides, camera, rest_z)
            mine = encoder.state_dict()
            encoder.load_state_dict({k: v for k, v in enc.items() if k in mine})
            readout.load_state_dict({k: v for k, v in ro.items() if k in readout.state_dict()})
            with torch.no_grad():
                maps = encoder.feature_maps(images)
                diff = float((readout(maps, gripper) - policy.module.actor.readout(maps, gripper)).abs().max())
        except (ValueError, RuntimeError):  # strides that do not fit the weights or the file's read-out
            continue
        if diff <= 1e-5:
            return PerceptionModule(encoder.requires_grad_(False).eval(), readout.requires_grad_(False).eval(), False,
                                    (torch.zeros(3), torch.ones(3)), None, meta.task, _module_view(meta.env or {}, s))
        closest = diff if closest is None else min(closest, diff)
    said = "no conv strides fit its weights" if closest is None else f"largest difference {closest:.3g}"
    raise ValueError(f"{path}: its keypoint module could not be rebuilt into one that places the block as the file "
                     f"does ({said}); compose from the encoder file instead")


def load_perception(path: str | Path) -> PerceptionModule:
    """A perception module from an encoder file with its read-out (eval/perception_probe.py --save-encoder,
    target "block" or "block-gripper") or from a composed policy file (:func:`perception_from_policy`), frozen,
    in eval mode; ValueError naming the problem otherwise."""
    from robo_asym.deploy.policy import is_policy_file

    if not Path(path).is_file():
        raise ValueError(f"perception module {path}: no such file (an encoder file from eval/perception_probe.py "
                         "--save-encoder, or a composed policy from robo-asym export --perception)")
    from robo_asym.io import file_sha256

    parts = perception_from_policy(path) if is_policy_file(path) else _perception_from_encoder_file(path)
    parts.encoder.requires_grad_(False).eval()
    parts.readout.requires_grad_(False).eval()
    parts.sha256 = file_sha256(path)
    return parts


def run_perception(cfg: Any, trained_sha256: str | None = None,
                   parts: PerceptionModule | None = None) -> PerceptionModule:
    """A run's ``percept_module`` (TrainConfig) loaded (or ``parts``, already loaded from that file) and
    checked: its task and view (camera, field of view, image size) must be the run's, and, given
    ``trained_sha256`` (the hash the run recorded when it trained), its file must be the one the run trained
    with. ValueError naming the difference otherwise."""
    path = cfg.percept_module
    parts = parts or load_perception(path)
    if trained_sha256 == "":
        raise ValueError(f"this run names percept_module {path} but records no hash of the file it trained with; "
                         "its checkpoint is damaged or was edited")
    if trained_sha256 is not None and parts.sha256 != trained_sha256:
        raise ValueError(f"percept_module {path} is not the file this run trained with (its SHA-256 changed); "
                         "put the original back at that path")
    if parts.task != cfg.task:
        raise ValueError(f"percept_module {path} reads {parts.task!r} frames, and this run is {cfg.task!r}")
    mine = {k: getattr(cfg.env, k) for k in parts.view}
    differ = [f"{k} {mine[k]!r} vs {parts.view[k]!r}" for k in mine if mine[k] != parts.view[k]]
    if differ:
        raise ValueError(f"percept_module {path} reads another view than this run's env (run vs module): "
                         f"{'; '.join(differ)}; set the run's --camera / --camera-fovy / --image-kind / --image-size")
    return parts


def compose_policy(perception: str | Path, controller: str | Path, out: str | Path, fmt: str = "torchscript",
                   weights: str | None = None, crop: Sequence[int] | None = None) -> Path:
    """Write one deployable pixel policy from a perception module and a percept controller
    (:class:`robo_asym.networks.actors.ModularPixelActor`).

    ``perception`` is an encoder file with its read-out (eval/perception_probe.py --save-encoder, target
    "block" or "block-gripper"), or a composed policy file, whose module is reused with another controller (read
    back by :func:`perception_from_policy`); ``controller`` a ``recurrent-percept`` run (or checkpoint) of the same
    task and image size, ideally trained under percept errors like the module's (--percept-bias-cm,
    --percept-noise-cm). The policy is written as ``robo-asym export`` writes one, so ``robo-asym eval`` and
    ``robo_asym.Policy`` run it. Every mismatch is refused (ValueError naming it) before anything is written."""
    import copy

    from robo_asym.algorithms.config import check_actor_weights
    from robo_asym.deploy.policy import check_crop
    from robo_asym.networks.actors import ExportedPixelActor, ModularPixelActor

    crop = check_crop(crop)
    if fmt not in EXPORT_FORMATS:
        raise ValueError(f"unknown export format {fmt!r}; valid: {list(EXPORT_FORMATS)}")
    if weights is not None:
        check_actor_weights(weights)
    parts = load_perception(perception)
    agent, cfg, ckpt = load_agent(controller)
    if cfg.agent.actor != "recurrent-percept":
        raise ValueError(f"{controller}: a controller must be a 'recurrent-percept' run (its actor reads the block's "
                         f"position), not {cfg.agent.actor!r}")
    if parts.task != cfg.task:
        raise ValueError(f"{perception} reads {parts.task!r} frames but the controller {controller} is for "
                         f"{cfg.task!r}")
    if cfg.percept_module:  # a controller trained on one module's estimates goes with that module only
        if Path(perception).resolve() != Path(cfg.percept_module).resolve():
            raise ValueError(f"{controller} trained on the estimates of {cfg.percept_module} (--percept-module), "
                             f"not {perception}; export it without --perception to compose it with its module")
        run_perception(cfg, ckpt.get("percept_module_sha256", ""), parts)
    percept_dim = agent.obs_spec.percept_dim
    if percept_dim != 3:
        raise ValueError(f"{controller}: its percept has {percept_dim} values; a perception module estimates the "
                         "block's position only (3), so a controller for push or pick_and_place is needed")
    if cfg.env.flicker > 0:
        raise ValueError(f"{controller} was trained with flicker {cfg.env.flicker:g}: its percept went blank with the "
                         "image, which a perception module's estimate never does; compose a controller trained "
                         "without flicker")
    weights = weights or cfg.eval_weights
    policy = agent.policy
    source = policy.actor_weights(weights)
    with torch.random.fork_rng(devices=[]):  # no global draw leaks out of the throwaway initialisations
        actor = ModularPixelActor(parts.encoder, parts.readout, parts.uses_gripper, parts.estimate_stats,
                                  parts.gripper_stats, copy.deepcopy(policy.proprio_norm),
                                  copy.deepcopy(policy.percept_norm), agent.obs_spec.goal_dim,
                                  agent.obs_spec.action_dim, core=cfg.agent.core,
                                  rnn_hidden_dim=cfg.agent.rnn_hidden_dim, mlp_hidden=cfg.agent.mlp_hidden,
                                  estimate_relative=parts.relative)
    actor.core.load_state_dict(source.core.state_dict())
    actor.head.load_state_dict(source.head.state_dict())
    module = ExportedPixelActor(actor, copy.deepcopy(policy.proprio_norm), copy.deepcopy(policy.goal_norm))
    module.requires_grad_(False)
    module = module.cpu().eval()
    what = f"{perception} + {ckpt['path']}"
    cfg = dataclasses.replace(cfg, env=cfg.env.replace(**parts.view))
    return _write_policy(module, agent, cfg, what, MODULAR_ACTOR, weights, out, fmt, crop, parts.view["image_size"])
