"""Perception probe: a fast proxy for transfer, minutes instead of a 2.5-hour policy run.

Trains the project's image encoder (the actor's ConvEncoder) with a linear head to regress the
block's position from camera images of one randomisation split, then reports the mean position
error (cm) on every split: a train-on x test-on table. A recipe (randomisation, augmentation,
image size, camera) whose encoder reads the block on unseen splits is a candidate for a policy
run; one that cannot is not. Choose with the `val` split; report heldout once.

    .venv/bin/python eval/perception_probe.py --train-split train --test-splits train,val,none \
        [--frames 3000] [--updates 2500] [--augment shift|shift+conv|none] [--pad 4] \
        [--rotate-deg 0] [--zoom 0] [--tilt-deg 0] [--target block|block-gripper] \
        [--encoder-head flatten|spatial-softmax] [--readout linear|mlp|mlp+gripper] [--ablate] [--image-size 84] \
        [--camera front] [--camera-fovy DEG] [--seed 0] [--cache DIR] [--splits-file F] \
        [--json eval/results/probe_train.json] [--save-encoder runs/probe/encoder.pt]

With --save-encoder the trained encoder is written to a file that `robo-asym train --init-encoder FILE`
(or `robo-asym distill --init-encoder FILE`) starts a run's actor from (robo_asym.networks.pretrained):
the probe doubles as a perception pretraining stage. Its architecture is the actor's default strides
with --encoder-channels, --feature-dim and --encoder-head (the file is refused by a run whose encoder
differs, naming the field; an actor with other --encoder-strides cannot use a probe file).

Choosing a viewpoint recipe: val's camera lies inside train's range (its upper half), so a probe
trained on train says nothing about a camera beyond train's range. eval/probe_splits.json adds
train-inner (train's camera and light ranges halved) and train-outer-camera (train's world with
val's camera): trained on train-inner and tested on train-outer-camera and val, a recipe must
extrapolate the camera as a policy trained on train must to reach heldout's, without heldout:

    .venv/bin/python eval/perception_probe.py --splits-file eval/probe_splits.json \
        --train-split train-inner --test-splits train-inner,train-outer-camera,val --rotate-deg 5 --zoom 0.08

The augmentation is the learner's own (an AgentConfig with augment, aug_pad, aug_rotate_deg, aug_zoom,
aug_tilt_deg, aug_colour_jitter and random_conv 0.5 for "shift+conv", through weak_augment and random_conv), so a
probe result names a setting the train and distill commands take as flags.

Read-outs (--readout): "linear" is the actor's auxiliary head, a linear map of the features; "mlp" a two-layer
MLP on them; "mlp+gripper" the MLP on the features and the gripper's world position (which every actor has in
its proprioception), so that the read-out can place the image in the world by the gripper it shows. With
--save-encoder the read-out and its normalisation are saved beside the encoder: the file is then a perception
module, and `robo-asym export PERCEPT_RUN --perception FILE` composes it with a recurrent-percept controller
into one deployable pixel policy (robo_asym.networks.actors.ModularPixelActor).
"keypoint" regresses no world position: a score map per keypoint on the conv stack's last map finds where the
block and the gripper are in the image (a spatial softmax, supervised with their true pixels through each frame's
camera), and geometry places the block (robo_asym.networks.keypoints): its pixel is cast onto the table through
the scene's nominal camera (what a robot's calibration says), corrected by how far that camera misplaces the
gripper, whose position the proprioception gives. A CNN finds a thing where it is in the image whatever the
camera did; only the correction has to absorb a camera that is not where its calibration says. Its rows add the
pixel errors, the error without the correction, and both from the true pixels (the geometry's own floor).
Saved with --save-encoder, it composes like the others (push, front or side camera).

--ablate adds a test row per randomisation group of the training split with that group as in `none`: which
randomisation makes the block hard to read.

Targets: "block" is the block's world position; "block-gripper" is the block relative to the
gripper, which the image shows directly (both are in it) and which a policy can turn into the world
position with its proprioception. A camera that moves changes where the block appears but not
much how far it is from the gripper, so the two targets separate "cannot find the block" from
"cannot place the image in the world". Either target's module composes into a policy: for "block-gripper"
the policy adds the gripper's known position back to the read-out's offset.

Frames: each episode is reset (a new domain sample and block/goal layout), then driven by random
actions; frames are taken at steps 0, 5 and 10, so the gripper is in several places and sometimes
occludes or moves the block. With --driver expert the task's scripted expert drives instead (its
actions plus Gaussian noise of std 0.2), and frames are taken at steps 0, 10, 20, 30 and 40: the
gripper reaches and occludes the block (and on pick grasps and carries it) as a policy's does.
Test frames use other env seeds than training frames. --replay RUN adds a "replay" test row: frames of
every 10th episode of a run's saved replay (every stored step alike, demonstrations included; the block's
position from the stored state), the frames a policy meets. With --train-on replay the training frames
come from the replay's other episodes instead of rendered ones. The --test-splits rows always come from
rendered episodes (--driver).
--mix-policy POLICY.pt --mix-frames N adds N training frames of episodes that an exported policy drives, at
the expert's frame steps. With a composed policy its own module is in the loop, so these are the states that
policy visits, its failures included (the expert's frames at steps 10-40 almost always have the gripper at
the block, so a module trained on them alone has never seen a gripper far from it late in an episode): one
DAgger step for the perception module. --extra-frames N adds N more frames of --driver's episodes, from a band of
env seeds of their own (EXTRA_SEEDS) and cached in a file of their own, so that a larger training set reuses the
cached render of a smaller one. --image-kind depth reads a depth camera (robo_asym.specs.encode_depth).
With --cache, the frames of each (task, split,
image size, camera, driver, count, seed) are kept as .npz files and read back, so several
augmentation settings train on identical data. Not a test: it prints a table and
writes JSON (with seed, revision and machine).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

import robo_asym
from robo_asym.algorithms.config import AgentConfig
from robo_asym.algorithms.kinds import ENCODER_HEADS
from robo_asym.algorithms.learner import weak_augment
from robo_asym.envs import EnvConfig
from robo_asym.evaluation import ExpertPolicy
from robo_asym.geometry import CameraGeometry, project
from robo_asym.io import atomic_write, atomic_write_json, git_revision, machine_info
from robo_asym.networks import init_weights_
from robo_asym.networks.encoders import ConvEncoder, apply_shift, colour_jitter, draw_shift, mlp, random_conv
from robo_asym.networks.keypoints import KeypointReadout
from robo_asym.randomisation import get_split
from robo_asym.specs import IMAGE_KINDS, PROPRIO_LAYOUT, block_position

AUGMENTS = ("shift", "shift+conv", "none")
TARGETS = ("block", "block-gripper")
FRAME_STEPS = {"random": (0, 5, 10), "expert": (0, 10, 20, 30, 40)}
#: --extra-frames' episodes start at env seed EXTRA_SEEDS + seed * 1_000_003: beyond every probe seed's training
#: (seed * 1_000_003 + episode), test (10_000_000 + ...) and mix (... + 5_000_000) episodes for seeds below 290.
#: (The thirty-first session's 24,000-frame push module, revision a9ac4b5, drew them from 3_000_000 on, which
#: are probe seed 3's training episodes shifted by 9.)
EXTRA_SEEDS = 300_000_000
DRIVERS = tuple(FRAME_STEPS)
EXPERT_NOISE = 0.2


def collect(env: EnvConfig, frames: int, seed: int, cache: Path | None = None,
            driver: str = "random", policy: str | None = None,
            keypoints: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """``frames`` (image uint8 (N, H, W, 3), block and gripper positions float32 (N, 6)) from episodes
    seeded seed, seed+1... and driven by ``driver`` (random actions, or the noisy scripted expert), or by the
    exported ``policy`` file (robo_asym.Policy, frames at the expert's steps); read
    from / written to ``cache`` when given. With ``keypoints`` the positions are (N, 10): then the pixel
    coordinates (u, v) of the block and of the gripper in each frame, through that episode's camera
    (FetchEnv.camera_geometry, robo_asym.geometry.project)."""
    path = None
    if cache is not None:
        # the split's spec is in the key: an edited splits file never reads stale frames
        fov = "" if env.camera_fovy is None else f"-fovy{env.camera_fovy:g}"
        fov += "" if env.image_kind == "rgb" else f"-{env.image_kind}"
        split = get_split(env.randomization)
        spec = hashlib.sha1(json.dumps(split.to_dict(), sort_keys=True).encode()).hexdigest()
        label = "".join(c if c.isalnum() or c in "-_" else "-" for c in split.name)  # "train+none:camera" too
        drive = "" if driver == "random" else f"_{driver}{EXPERT_NOISE:g}-{'-'.join(map(str, FRAME_STEPS[driver]))}"
        if policy is not None:
            from robo_asym.io import file_sha256

            drive = f"_policy-{file_sha256(policy)[:12]}-{'-'.join(map(str, FRAME_STEPS['expert']))}"
        # peek_push's targets became the block's position (specs.block_position), not achieved_goal: a new name
        # so that frames cached before cannot be read with the old targets (on the other tasks they are the same)
        target = "_block" if env.task == "peek_push" else ""
        kp = "_kp1" if keypoints else ""  # the label convention's version (robo_asym.geometry)
        name = (f"{env.task}{target}_{label}-{spec[:8]}_{env.image_size}_{env.camera}{fov}{drive}_"
                f"{frames}_{seed}{kp}.npz")
        path = cache / name
        # frames rendered with keypoints serve a probe without them too (the same episodes, fewer columns)
        for found, columns in ((path, None), (path.with_name(name.replace(".npz", "_kp1.npz")), 6)):
            if found.exists():
                with np.load(found) as z:
                    return z["images"], z["targets"][:, :columns]
    sim = robo_asym.make(env)
    rng = np.random.default_rng(seed)
    grip = slice(*PROPRIO_LAYOUT["grip_pos"])
    steps = FRAME_STEPS["expert" if policy is not None else driver]
    expert = ExpertPolicy(env.task) if driver == "expert" and policy is None else None
    driving = robo_asym.Policy.load(policy) if policy is not None else None
    images, targets = [], []
    ep = 0
    try:
        while len(images) < frames:
            obs, _ = sim.reset(seed=seed + ep)
            ep += 1
            if expert is not None:
                expert.reset(1)
            if driving is not None:
                driving.reset()
            for t in range(steps[-1] + 1):
                if t in steps and len(images) < frames:
                    images.append(obs["image"])
                    where = [block_position(obs["achieved_goal"], obs["state"]), obs["proprio"][grip]]
                    if keypoints:
                        where.append(project(np.stack(where[:2]), sim.camera_geometry()).reshape(4))
                    targets.append(np.concatenate(where))
                if t < steps[-1]:
                    if driving is not None:
                        action = driving.act(obs["image"], obs["proprio"], obs["desired_goal"])
                    elif expert is None:
                        action = rng.uniform(-1, 1, 4).astype(np.float32)
                    else:
                        action = expert.act({k: v[None] for k, v in obs.items()}, np.array([t == 0]))[0]
                        action = np.clip(action + rng.normal(0, EXPERT_NOISE, 4), -1, 1).astype(np.float32)
                        expert.executed(action[None])
                    obs, *_ = sim.step(action)
    finally:
        sim.close()
    out = np.stack(images), np.stack(targets).astype(np.float32)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(path, lambda f: np.savez(f, images=out[0], targets=out[1]))
    return out


#: Every REPLAY_HOLDOUT-th episode of a replay (index % REPLAY_HOLDOUT == REPLAY_HOLDOUT - 1) is kept for testing.
REPLAY_HOLDOUT = 10


def replay_file(source: str | Path) -> Path:
    """A saved replay: the file itself, or the newest ``checkpoints/replay-*.npz`` of a run directory
    (``robo-asym train --save-replay``); ValueError naming what is missing."""
    path = Path(source)
    if path.is_dir():
        found = sorted((path / "checkpoints").glob("replay-*.npz"))
        if not found:
            raise ValueError(f"--replay {source}: no checkpoints/replay-*.npz in this run directory; train with "
                             "--save-replay, or give a replay file")
        return found[-1]
    if not path.is_file():
        raise ValueError(f"--replay {source}: no such run directory or replay file")
    return path


def replay_image_kind(path: Path) -> str | None:
    """What the camera of the run that saved replay ``path`` measured ("rgb" or "depth"), read from that run's
    config.json (``RUN/checkpoints/replay-*.npz``); None for a replay file outside a run directory."""
    config = path.parent.parent / "config.json" if path.parent.name == "checkpoints" else None
    if config is None or not config.is_file():
        return None
    return json.loads(config.read_text())["config"]["env"].get("image_kind", "rgb")


def replay_frames(path: Path, frames: int, test_frames: int, seed: int, image_size: int
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Training and test frames from a policy's own replay: ``frames`` and ``test_frames`` (image, block and
    gripper position) drawn uniformly from the stored steps of the training episodes and of the held-out
    ones (every REPLAY_HOLDOUT-th), each part with its own generator (``default_rng((seed, 0))``, ``((seed,
    1))``: the test frames do not depend on ``frames``), and the test frames' episode indices. The images
    are streamed: RAM holds the chosen frames and one episode."""
    from robo_asym.replay.buffer import npz_rows

    with np.load(path) as z:
        try:
            n = int(z["ring.num_filled"])
            lengths = np.asarray(z["length"][:n])
            state, achieved, proprio = z["obs.state"], z["obs.achieved_goal"], z["obs.proprio"]
        except KeyError as exc:
            raise ValueError(f"{path}: not a replay file written by --save-replay (no {exc})") from None
    episodes = np.arange(n)
    held = episodes % REPLAY_HOLDOUT == REPLAY_HOLDOUT - 1
    def draw(mask: np.ndarray, count: int) -> list[tuple[int, int]]:
        # a generator per part: the test frames are the same whatever number of training frames is drawn
        rng = np.random.default_rng((seed, int(mask is held)))
        steps = [(int(i), t) for i in episodes[mask] for t in range(int(lengths[i]) + 1)]
        if count > len(steps):
            raise ValueError(f"{path}: {count} frames asked, {len(steps)} stored in its "
                             f"{'held-out' if mask is held else 'training'} episodes")
        return [steps[k] for k in sorted(rng.choice(len(steps), size=count, replace=False))]

    chosen = {"train": draw(~held, frames), "test": draw(held, test_frames)}
    grip = slice(*PROPRIO_LAYOUT["grip_pos"])
    out = {}
    for part, picks in chosen.items():
        out[part] = (np.empty((len(picks), image_size, image_size, 3), np.uint8),
                     np.array([np.concatenate([block_position(achieved[i, t], state[i, t]), proprio[i, t, grip]])
                               for i, t in picks], np.float32).reshape(len(picks), 6))
    wanted: dict[int, list[tuple[str, int, int]]] = {}
    for part, picks in chosen.items():
        for slot, (i, t) in enumerate(picks):
            wanted.setdefault(i, []).append((part, slot, t))
    last = max(wanted)
    for i, row in enumerate(npz_rows(path, "obs.image")):
        if i in wanted:
            if row.shape[1:] != (image_size, image_size, 3):
                raise ValueError(f"{path}: its images are {row.shape[1:]}, the probe's --image-size {image_size}")
            for part, slot, t in wanted[i]:
                out[part][0][slot] = row[t]
        if i == last:
            break
    return (out["train"][0], out["train"][1], out["test"][0], out["test"][1],
            np.array([i for i, _ in chosen["test"]], np.int64))


def target_of(positions: np.ndarray, target: str) -> np.ndarray:
    """The regressed quantity (N, 3) from :func:`collect`'s (N, 6) block and gripper positions."""
    return positions[:, :3] if target == "block" else positions[:, :3] - positions[:, 3:6]


def augmentation(args: argparse.Namespace) -> AgentConfig:
    """The learner's augmentation settings that ``--augment/--pad/--rotate-deg/--zoom/--tilt-deg/--colour-jitter``
    name."""
    on = args.augment != "none"
    return AgentConfig(augment=on, aug_pad=args.pad, aug_rotate_deg=args.rotate_deg if on else 0.0,
                       aug_zoom=args.zoom if on else 0.0, aug_tilt_deg=args.tilt_deg if on else 0.0,
                       aug_colour_jitter=args.colour_jitter if on else 0.0,
                       random_conv=0.5 if args.augment == "shift+conv" else 0.0)


#: What the probe's read-out sees: "linear" is the actor's auxiliary head (a linear map of the image features);
#: "mlp" a two-layer MLP on them; "mlp+gripper" the MLP on the features and the gripper's world position (which
#: the actor has in its proprioception), so that it can place the image in the world by the gripper it shows.
#: "keypoint" finds where the block and the gripper are in the image instead (:func:`keypoint_world`).
READOUTS = ("linear", "mlp", "mlp+gripper", "keypoint")
READOUT_HIDDEN = (256, 256)


class Probe(nn.Module):
    """ConvEncoder (the actor's) + a read-out (:data:`READOUTS`) -> normalised block position, or for
    "keypoint" the block's and the gripper's pixel coordinates (u, v) divided by the image size, (N, 4)."""

    def __init__(self, image_size: int, head: str = "flatten", channels: int = 32, feature_dim: int = 64,
                 readout: str = "linear", view: tuple[CameraGeometry, float] | None = None) -> None:
        """``view``: the nominal camera and the block's resting height (:func:`nominal_view`), which the
        "keypoint" read-out places the block with."""
        super().__init__()
        if readout not in READOUTS:
            raise ValueError(f"unknown probe read-out {readout!r}; valid: {list(READOUTS)}")
        self.encoder = ConvEncoder((image_size, image_size, 3), channels, feature_dim=feature_dim,
                                   head=head)  # type: ignore[arg-type]
        self.readout = readout
        if readout == "keypoint":
            if view is None:
                raise ValueError("the keypoint read-out needs the nominal camera and the block's resting height")
            self.head = KeypointReadout(channels, image_size, self.encoder.strides, *view)
            return
        width = self.encoder.feature_dim + (3 if readout == "mlp+gripper" else 0)
        self.head = nn.Linear(width, 3) if readout == "linear" else mlp(width, READOUT_HIDDEN, 3)

    def forward(self, images: torch.Tensor, gripper: torch.Tensor | None = None) -> torch.Tensor:
        """``images`` uint8 (N, H, W, 3), ``gripper`` (N, 3) normalised (read by "mlp+gripper" only)."""
        if self.readout == "keypoint":  # (N, 4): u, v of the block and of the gripper over the image size
            return self.head.pixels(self.encoder.feature_maps(images)) / self.head.size
        z = self.encoder(images)
        if self.readout == "mlp+gripper":
            if gripper is None:
                raise ValueError("the mlp+gripper read-out needs the gripper's position")
            z = torch.cat([z, gripper], dim=-1)
        return self.head(z)


def train_probe(images: np.ndarray, targets: np.ndarray, args: argparse.Namespace,
                gripper: np.ndarray | None = None, pixels: np.ndarray | None = None,
                view: tuple[CameraGeometry, float] | None = None) -> tuple[Probe, dict]:
    """The probe trained on ``images`` -> ``targets`` (N, 3); ``gripper`` (N, 3) world positions feed the
    "mlp+gripper" read-out, and the "keypoint" read-out learns ``pixels`` (N, 4) instead (:func:`collect`'s
    keypoints) and places the block with ``view`` (:func:`nominal_view`). Returns it and its normalisation
    (``mean``/``std`` of the targets, ``grip_mean``/``grip_std`` of the gripper)."""
    gen = torch.Generator().manual_seed(args.seed)
    with torch.random.fork_rng(devices=[]):  # the default initialisation's draws; init_weights_ uses gen
        probe = Probe(images.shape[1], args.encoder_head, args.encoder_channels, args.feature_dim, args.readout,
                      view)
    probe = init_weights_(probe, gen)
    opt = torch.optim.Adam(probe.parameters(), lr=1e-3)
    mean, std = targets.mean(0), targets.std(0) + 1e-6
    norm = {"mean": mean, "std": std}
    if probe.readout == "keypoint":
        probe, loss = train_keypoints(probe, opt, gen, images, pixels, args)
        return probe, {**norm, "final_loss": loss, "view": view}
    grip = None
    if probe.readout == "mlp+gripper":
        if gripper is None:
            raise ValueError("the mlp+gripper read-out needs the gripper's positions")
        norm["grip_mean"], norm["grip_std"] = gripper.mean(0), gripper.std(0) + 1e-6
        grip = torch.from_numpy((gripper - norm["grip_mean"]) / norm["grip_std"]).float()
    x = torch.from_numpy(images)
    y = torch.from_numpy((targets - mean) / std)
    for _ in range(args.updates):
        idx = torch.randint(0, len(x), (args.batch,), generator=gen)
        batch = weak_augment(x[idx], args.aug, gen)
        if args.aug.random_conv > 0:
            batch = random_conv(batch, args.aug.random_conv, gen)
        loss = (probe(batch, None if grip is None else grip[idx]) - y[idx]).pow(2).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    return probe.eval(), {**norm, "final_loss": float(loss.item())}


def train_keypoints(probe: Probe, opt: torch.optim.Optimizer, gen: torch.Generator, images: np.ndarray,
                    pixels: np.ndarray | None, args: argparse.Namespace) -> tuple[Probe, float]:
    """The "keypoint" read-out trained to put the block and the gripper where they are in the image (squared
    error of the pixel coordinates over the image size), and its last loss. The random shift moves the labels
    with the image; rotation, zoom and tilt are refused for it (parse_args)."""
    if pixels is None:
        raise ValueError("the keypoint read-out needs the frames' keypoints (collect(..., keypoints=True))")
    size = images.shape[1]
    x, y = torch.from_numpy(images), torch.from_numpy(pixels.astype(np.float32) / size)
    lo, hi = (r / size for r in probe.head.reach)
    for _ in range(args.updates):
        idx = torch.randint(0, len(x), (args.batch,), generator=gen)
        batch, labels = x[idx], y[idx]
        if args.aug.augment and args.aug.aug_pad > 0:
            batch, labels = shift_with_pixels(batch, labels, args.aug.aug_pad, gen)
        batch = colour_jitter(batch, args.aug.aug_colour_jitter, gen)  # photometric: the labels stay
        if args.aug.random_conv > 0:
            batch = random_conv(batch, args.aug.random_conv, gen)
        # a keypoint outside the cell centres' square cannot be predicted (the softmax's expectation stays inside
        # it): it teaches nothing and is left out of the loss (keypoint_row reports how often that happens)
        inside = ((labels >= lo) & (labels <= hi)).view(-1, 2, 2).all(-1).repeat_interleave(2, dim=1).float()
        loss = ((probe(batch) - labels).pow(2) * inside).sum() / inside.sum().clamp(min=1)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    return probe.eval(), float(loss.item())


def shift_with_pixels(images: torch.Tensor, pixels: torch.Tensor, pad: int, gen: torch.Generator
                      ) -> tuple[torch.Tensor, torch.Tensor]:
    """The learner's random shift (encoders.draw_shift, apply_shift) of ``images`` (B, H, W, 3), with the
    keypoints ``pixels`` (B, 2K: u, v pairs over the image size) moved with the picture."""
    offsets = draw_shift(len(images), pad, gen)  # (dy, dx): a point moves by -(dx, dy)
    moved = pixels - offsets.flip(1).repeat(1, pixels.shape[1] // 2).float() / images.shape[-2]
    return apply_shift(images, offsets), moved


@torch.no_grad()
def keypoint_world(probe: Probe, pixels: np.ndarray, gripper: np.ndarray, correct: bool = True) -> np.ndarray:
    """The block's world position (N, 3) from pixels (N, 4: u, v of the block and of the gripper) and the
    gripper's world position (N, 3), placed by the probe's read-out (robo_asym.networks.keypoints)."""
    out = probe.head.place(torch.from_numpy(np.asarray(pixels, np.float32)),
                           torch.from_numpy(np.asarray(gripper, np.float32)), correct=correct)
    return out.numpy().astype(np.float64)


@torch.no_grad()
def errors_cm(probe: Probe, norm: dict, images: np.ndarray, targets: np.ndarray,
              gripper: np.ndarray | None = None, pixels: np.ndarray | None = None) -> np.ndarray:
    """Per-frame error vectors ``(N, 3)`` in cm: where the probe puts the target minus where it is
    (``gripper`` (N, 3) world positions for the "mlp+gripper" read-out)."""
    if probe.readout == "keypoint":
        if gripper is None:
            raise ValueError("the keypoint read-out needs the gripper's positions")
        pixels = keypoint_pixels(probe, images) if pixels is None else pixels
        block = keypoint_world(probe, pixels, gripper)
        return (block - targets) * 100
    grip = None
    if "grip_mean" in norm:
        if gripper is None:
            raise ValueError("the mlp+gripper read-out needs the gripper's positions")
        grip = torch.from_numpy((gripper - norm["grip_mean"]) / norm["grip_std"]).float()
    pred = torch.cat([probe(torch.from_numpy(images[i : i + 256]), None if grip is None else grip[i : i + 256])
                      for i in range(0, len(images), 256)])
    pos = pred.numpy() * norm["std"] + norm["mean"]
    return (pos - targets) * 100


@torch.no_grad()
def keypoint_pixels(probe: Probe, images: np.ndarray) -> np.ndarray:
    """The "keypoint" read-out's (u, v) of the block and of the gripper, in pixels, (N, 4)."""
    out = torch.cat([probe(torch.from_numpy(images[i : i + 256])) for i in range(0, len(images), 256)])
    return out.numpy().astype(np.float64) * images.shape[1]


def keypoint_row(probe: Probe, pixels: np.ndarray, positions: np.ndarray) -> dict[str, float]:
    """What the "keypoint" read-out adds to a split's row: its mean pixel errors (block, gripper), the block's
    world error without the gripper's correction (robo_asym.networks.keypoints), beside the corrected one, and both
    errors from the true pixels: what the geometry alone costs under the split's camera; and the share of frames
    whose block or gripper lies where the read-out cannot reach (outside the cell centres' square)."""
    lo, hi = probe.head.reach
    uv = positions[:, 6:10]
    out = ~((uv >= lo) & (uv <= hi)).reshape(-1, 2, 2).all(-1)
    px = np.linalg.norm((pixels - uv).reshape(-1, 2, 2), axis=2).mean(0)
    def world_cm(uv: np.ndarray, correct: bool) -> float:
        block = keypoint_world(probe, uv, positions[:, 3:6], correct=correct)
        return float(np.linalg.norm(block - positions[:, :3], axis=1).mean() * 100)

    # the geometry's own floor: the true pixels through the nominal camera, with and without the correction
    return {"block_px": float(px[0]), "gripper_px": float(px[1]), "uncorrected_cm": world_cm(pixels, False),
            "true_pixels_cm": world_cm(uv, True), "true_pixels_uncorrected_cm": world_cm(uv, False),
            "block_out_of_reach": float(out[:, 0].mean()), "gripper_out_of_reach": float(out[:, 1].mean())}


def nominal_view(env: EnvConfig) -> tuple[CameraGeometry, float]:
    """The scene's camera without randomisation (the ``none`` split's: a robot's calibration) and the block's
    resting height on the table, read from one reset of ``env`` with ``randomization="none"``."""
    sim = robo_asym.make(env.replace(randomization="none"))
    try:
        obs, _ = sim.reset(seed=0)
        return sim.camera_geometry(), float(block_position(obs["achieved_goal"], obs["state"])[2])
    finally:
        sim.close()


def rendered_episodes(count: int, driver: str) -> np.ndarray:
    """The episode index of each of :func:`collect`'s ``count`` frames (len(FRAME_STEPS[driver]) per episode)."""
    return np.arange(count) // len(FRAME_STEPS[driver])


def error_row(errors: np.ndarray, episodes: np.ndarray | None = None) -> dict[str, float]:
    """A split's row from per-frame error vectors ``(N, 3)`` (cm): the mean distance the tables report, its
    median and 90th percentile (do a few gross misses make the mean?), and, given each frame's episode,
    the error split as a policy meets it (eval/percept_noise.py): ``bias_cm``, the mean length of each
    episode's mean error (an offset that stays for the episode; with a handful of frames per episode it
    keeps a share of the jitter), and ``jitter_cm``, the mean distance of a frame's error from its
    episode's (what a memory can average away). Episodes with one frame count in neither."""
    dist = np.linalg.norm(errors, axis=1)
    row = {"error_cm": float(dist.mean()), "median_cm": float(np.median(dist)),
           "p90_cm": float(np.percentile(dist, 90))}
    if episodes is not None:
        ids, inverse, counts = np.unique(episodes, return_inverse=True, return_counts=True)
        means = np.stack([errors[inverse == k].mean(axis=0) for k in range(len(ids))])
        keep = counts >= 2
        if keep.any():
            row["bias_cm"] = float(np.linalg.norm(means[keep], axis=1).mean())
            frames = keep[inverse]
            row["jitter_cm"] = float(np.linalg.norm(errors[frames] - means[inverse[frames]], axis=1).mean())
    return row


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--task", default="push", choices=("push", "pick_and_place"))
    p.add_argument("--train-split", default="train")
    p.add_argument("--test-splits", default="train,val,none",
                   help="comma-separated; heldout belongs in the final report only, once a recipe is chosen")
    p.add_argument("--frames", type=int, default=3000, help="training frames")
    p.add_argument("--extra-frames", type=int, default=0,
                   help="N more training frames of --driver's episodes, from other env seeds and cached apart, so "
                        "that a larger set reuses a smaller one's render: --frames 12000 --extra-frames 12000 trains "
                        "on 24,000 (default 0)")
    p.add_argument("--test-frames", type=int, default=600, help="frames per test split")
    p.add_argument("--updates", type=int, default=2500)
    p.add_argument("--batch", type=int, default=64)
    p.add_argument("--augment", default="shift", choices=AUGMENTS)
    p.add_argument("--pad", type=int, default=4, help="random-shift padding (pixels), as --aug-pad")
    p.add_argument("--rotate-deg", type=float, default=0.0, help="random rotation range, as --aug-rotate-deg")
    p.add_argument("--zoom", type=float, default=0.0, help="random zoom (log factor), as --aug-zoom")
    p.add_argument("--tilt-deg", type=float, default=0.0, help="random pan/tilt (degrees), as --aug-tilt-deg")
    p.add_argument("--colour-jitter", type=float, default=0.0,
                   help="photometric jitter strength (gamma, channel gains, brightness, contrast), as "
                        "--aug-colour-jitter")
    p.add_argument("--target", default="block", choices=TARGETS)
    p.add_argument("--encoder-head", default="flatten", choices=ENCODER_HEADS, help="as --encoder-head")
    p.add_argument("--encoder-channels", type=int, default=AgentConfig.encoder_channels, help="as --encoder-channels")
    p.add_argument("--feature-dim", type=int, default=AgentConfig.feature_dim, help="as --feature-dim")
    p.add_argument("--readout", default="linear", choices=READOUTS,
                   help="what reads the block off the encoder's features: linear (the actor's auxiliary head), an "
                        "MLP, or an MLP that also sees the gripper's world position (the actor's proprioception)")
    p.add_argument("--ablate", action="store_true",
                   help="also test on the training split without each of its randomisation groups in turn (that "
                        "group as in 'none'): which randomisation makes the block hard to read")
    p.add_argument("--mix-policy", default=None, metavar="POLICY.pt",
                   help="add --mix-frames training frames from episodes that this exported policy drives (a composed "
                        "policy with its own module in the loop: the states it visits, failures included), at the "
                        "expert's frame steps; the test rows stay --driver's")
    p.add_argument("--mix-frames", type=int, default=0, help="how many --mix-policy frames (default 0)")
    p.add_argument("--driver", default="random", choices=DRIVERS,
                   help="what moves the arm while frames are taken: random actions or the noisy scripted expert")
    p.add_argument("--replay", default=None, metavar="RUN_OR_FILE",
                   help="a policy's own replay (a run directory trained with --save-replay, or its replay file): its "
                        "held-out episodes add a 'replay' test row, the frames a policy meets")
    p.add_argument("--train-on", default="rendered", choices=("rendered", "replay"),
                   help="training frames: rendered episodes (--train-split, --driver) or the --replay's own")
    p.add_argument("--cache", default=None, help="folder for the collected frames (reused across settings)")
    p.add_argument("--splits-file", default=None,
                   help="add the splits of a JSON file (e.g. eval/probe_splits.json: train-inner, train-outer-camera)")
    p.add_argument("--image-size", type=int, default=84)
    p.add_argument("--camera", default="front")
    p.add_argument("--image-kind", default="rgb", choices=IMAGE_KINDS,
                   help="what the camera measures: rgb, or depth (as train's --image-kind)")
    p.add_argument("--camera-fovy", type=float, default=None,
                   help="the camera's field of view in degrees, as train's --camera-fovy (default: the scene's)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--torch-threads", type=int, default=2)
    p.add_argument("--json", default=None,
                   help="default: eval/results/probe_<split>_<target>_<augment>_pad<P>_rot<R>_zoom<Z>_seed<S>.json")
    p.add_argument("--save-encoder", default=None, metavar="FILE",
                   help="also write the trained encoder, for robo-asym train|distill --init-encoder FILE")
    args = p.parse_args(argv)
    if args.save_encoder:  # refused now, not after minutes of collection and training
        out = Path(args.save_encoder)
        if out.is_dir():
            p.error(f"--save-encoder {out} is a directory; give a file name, e.g. {out / 'encoder.pt'}")
        parent = out.parent if str(out.parent) else Path(".")
        if parent.exists() and not (parent.is_dir() and os.access(parent, os.W_OK)):
            p.error(f"--save-encoder {out}: cannot write into {parent}")
    for name in ("frames", "test_frames", "updates", "batch", "encoder_channels", "feature_dim"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1")
    if args.splits_file:
        from robo_asym.randomisation import load_splits

        try:
            load_splits(args.splits_file)
        except ValueError as exc:
            p.error(str(exc))
    if args.train_on == "replay" and not args.replay:
        p.error("--train-on replay needs --replay RUN_OR_FILE (a run trained with --save-replay)")
    if args.replay:
        try:
            args.replay = replay_file(args.replay)
        except ValueError as exc:
            p.error(str(exc))
        kind = replay_image_kind(args.replay)
        if kind is not None and kind != args.image_kind:
            p.error(f"--replay {args.replay} holds {kind} images and --image-kind is {args.image_kind}; "
                    f"give --image-kind {kind}")
    if args.readout == "keypoint":
        # what the read-out cannot do yet, refused before any frame is rendered
        if args.rotate_deg or args.zoom or args.tilt_deg:
            p.error("--readout keypoint moves its pixel labels with the random shift only: give --rotate-deg, "
                    "--zoom and --tilt-deg 0")
        if args.target != "block":
            p.error("--readout keypoint places the block itself (through the camera): give --target block")
        if args.replay:
            p.error("--readout keypoint needs pixel labels, which a saved replay does not hold: no --replay")
        if args.task != "push":
            p.error(f"--readout keypoint places the block on the table, where push keeps it; {args.task} lifts it "
                    "(valid with keypoint: --task push)")
        if args.camera not in ("front", "side"):
            p.error(f"--readout keypoint casts pixels through the camera's calibration, which a camera that moves "
                    f"with the arm does not have: --camera {args.camera} (valid with keypoint: front, side)")
    if args.augment == "none" and (args.rotate_deg or args.zoom or args.tilt_deg or args.colour_jitter):
        p.error("--rotate-deg, --zoom, --tilt-deg and --colour-jitter need an augmentation: --augment shift or "
                "shift+conv")
    try:
        args.aug = augmentation(args)
        args.aug.check_view_camera(args.camera, args.camera_fovy)
        args.aug.check_image_kind(args.image_kind)
    except ValueError as exc:
        p.error(str(exc))
    # every split and env option checked before any frame is rendered
    args.tests = [s.strip() for s in args.test_splits.split(",") if s.strip()]
    try:
        args.env = EnvConfig(task=args.task, randomization=args.train_split, image_size=args.image_size,
                             camera=args.camera, camera_fovy=args.camera_fovy, image_kind=args.image_kind)
        for split in args.tests:
            args.env.replace(randomization=split)
    except ValueError as exc:
        p.error(str(exc))
    if args.extra_frames < 0:
        p.error(f"--extra-frames must be >= 0, got {args.extra_frames}")
    if args.extra_frames and args.train_on != "rendered":
        p.error("--extra-frames adds rendered frames: not with --train-on replay")
    if args.mix_policy or args.mix_frames:
        if not (args.mix_policy and args.mix_frames >= 1):
            p.error("--mix-policy FILE and --mix-frames N (>= 1) go together")
        if args.train_on != "rendered":
            p.error("--mix-policy adds rendered frames: not with --train-on replay")
        try:
            meta = robo_asym.Policy.load(args.mix_policy).meta
        except ValueError as exc:
            p.error(f"--mix-policy: {exc}")
        theirs = EnvConfig.from_dict(meta.env) if meta.env else EnvConfig(task=meta.task, image_size=meta.image_size)
        view = ("task", "camera", "camera_fovy", "image_kind", "image_size")
        differ = [f"{k} {getattr(args.env, k)!r} vs {getattr(theirs, k)!r}" for k in view
                  if getattr(args.env, k) != getattr(theirs, k)]
        if differ:
            p.error(f"--mix-policy {args.mix_policy} sees another world than the probe's (probe vs policy): "
                    f"{'; '.join(differ)}")
    args.ablations = ablations(args.train_split) if args.ablate else {}
    if args.ablate and not args.ablations:
        p.error(f"--ablate: the training split {args.train_split!r} randomises no group")
    return args


def readout_payload(probe: Probe, norm: dict, target: str) -> dict:
    """The probe's read-out as plain tensors and lists: its kind, weights and normalisation, beside the encoder
    in a --save-encoder file, so that encoder and read-out together are a perception module."""
    out = {"kind": probe.readout, "target": target,
           "state_dict": {k: v.detach().to("cpu", torch.float32).clone() for k, v in probe.head.state_dict().items()}}
    if isinstance(probe.head, KeypointReadout):  # the calibration it places the block with (also in its weights)
        return {**out, "camera": norm["view"][0].to_dict(), "rest_z": float(norm["view"][1])}
    out["hidden"] = list(READOUT_HIDDEN)
    out.update({k: [float(x) for x in norm[k]] for k in ("mean", "std", "grip_mean", "grip_std") if k in norm})
    return out


def ablations(split: str) -> dict:
    """``{"<split> without <group>": Split}`` for each group ``split`` randomises: that group as in ``none``."""
    from robo_asym.randomisation import swap_groups

    base = get_split(split)
    return {f"{base.name} without {g}": swap_groups(base, "none", [g]) for g in base.groups}


def main(argv: list[str] | None = None) -> dict:
    args = parse_args(argv)
    torch.set_num_threads(args.torch_threads)
    t0 = time.time()
    cache = Path(args.cache) if args.cache else None
    tests: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}  # replay row: images, positions, episodes
    if args.replay:
        try:
            replay_train = args.frames if args.train_on == "replay" else 0
            images, positions, *held_out = replay_frames(args.replay, replay_train, args.test_frames, args.seed,
                                                         args.image_size)
        except ValueError as exc:
            raise SystemExit(f"perception_probe: {exc}") from None
        tests["replay"] = tuple(held_out)
    keypoints = args.readout == "keypoint"
    if args.train_on == "rendered":
        sets = [collect(args.env, args.frames, seed=args.seed * 1_000_003, cache=cache, driver=args.driver,
                        keypoints=keypoints)]
        if args.extra_frames:  # a band of env seeds of their own: no other seed's training, test or mix episodes
            sets.append(collect(args.env, args.extra_frames, seed=EXTRA_SEEDS + args.seed * 1_000_003, cache=cache,
                                driver=args.driver, keypoints=keypoints))
        if args.mix_policy:
            sets.append(collect(args.env, args.mix_frames, seed=args.seed * 1_000_003 + 5_000_000, cache=cache,
                                policy=args.mix_policy, keypoints=keypoints))
        images, positions = (np.concatenate(parts) for parts in zip(*sets))
    targets = target_of(positions, args.target)
    t_collect = time.time() - t0
    view = nominal_view(args.env) if keypoints else None
    probe, norm = train_probe(images, targets, args, gripper=positions[:, 3:6],
                              pixels=positions[:, 6:10] if keypoints else None, view=view)
    t_train = time.time() - t0 - t_collect
    rows = {}

    def row(test_images: np.ndarray, test_positions: np.ndarray, test_episodes: np.ndarray) -> dict:
        test_targets = target_of(test_positions, args.target)
        pixels = keypoint_pixels(probe, test_images) if keypoints else None
        errors = errors_cm(probe, norm, test_images, test_targets, gripper=test_positions[:, 3:6], pixels=pixels)
        extra = keypoint_row(probe, pixels, test_positions) if keypoints else {}
        return {**error_row(errors, test_episodes), **extra,
                "mean_baseline_cm": float(np.linalg.norm(norm["mean"] - test_targets, axis=1).mean() * 100)}

    for split, held_out_frames in tests.items():
        rows[split] = row(*held_out_frames)
    for split, spec in [*((s, s) for s in args.tests), *args.ablations.items()]:
        test_images, test_positions = collect(args.env.replace(randomization=spec), args.test_frames,
                                              seed=10_000_000 + args.seed * 1_000_003, cache=cache,
                                              driver=args.driver, keypoints=keypoints)
        rows[split] = row(test_images, test_positions, rendered_episodes(len(test_images), args.driver))
    report = {
        "benchmark": "perception_probe", "task": args.task, "train_split": args.train_split,
        "augment": args.augment, "aug_pad": args.pad, "aug_rotate_deg": args.aug.aug_rotate_deg,
        "aug_zoom": args.aug.aug_zoom, "aug_tilt_deg": args.aug.aug_tilt_deg,
        "aug_colour_jitter": args.aug.aug_colour_jitter, "target": args.target,
        "encoder_head": args.encoder_head, "encoder_channels": args.encoder_channels, "feature_dim": args.feature_dim,
        "readout": args.readout,
        "image_size": args.image_size,
        "camera": args.camera, "camera_fovy": args.camera_fovy, "image_kind": args.image_kind, "driver": args.driver,
        "frames": args.frames, "extra_frames": args.extra_frames, "train_frames": len(images),
        "mix_policy": args.mix_policy, "mix_frames": args.mix_frames if args.mix_policy else 0,
        "replay": None if args.replay is None else str(args.replay), "train_on": args.train_on,
        "splits_file": args.splits_file,
        "splits": {name: get_split(name).to_dict() for name in [args.train_split, *args.tests]},
        "ablations": {name: spec.to_dict() for name, spec in args.ablations.items()},
        "test_frames": args.test_frames, "updates": args.updates, "batch": args.batch, "seed": args.seed,
        "final_loss": norm["final_loss"], "collect_s": t_collect,
        "nominal_camera": view[0].to_dict() if keypoints else None,
        "rest_z": view[1] if keypoints else None, "train_s": t_train, "results": rows,
        "revision": git_revision(), "machine": machine_info(),
    }
    tag = f"{args.augment.replace('+', '-')}_pad{args.pad}_rot{args.aug.aug_rotate_deg:g}_zoom{args.aug.aug_zoom:g}"
    tag += f"_tilt{args.aug.aug_tilt_deg:g}" if args.aug.aug_tilt_deg else ""
    tag += f"_jitter{args.aug.aug_colour_jitter:g}" if args.aug.aug_colour_jitter else ""
    tag += "_ssm" if args.encoder_head == "spatial-softmax" else ""
    tag += "" if args.readout == "linear" else f"_{args.readout.replace('+', '-')}"
    tag += "" if args.camera_fovy is None else f"_fovy{args.camera_fovy:g}"
    tag += "" if args.camera == "front" else f"_{args.camera}"
    tag += "" if args.image_kind == "rgb" else f"_{args.image_kind}"
    tag += "" if args.driver == "random" or args.train_on == "replay" else f"_{args.driver}"
    tag += f"_extra{args.extra_frames}" if args.extra_frames else ""
    tag += f"_mix{args.mix_frames}-{Path(args.mix_policy).stem}" if args.mix_policy else ""
    tag += f"_replay-{Path(args.replay).stem}" if args.replay else ""
    tag += "_trained-on-replay" if args.train_on == "replay" else ""
    tag = f"{args.task}_{tag}" if args.task != "push" else tag
    path = Path(args.json or f"eval/results/probe_{args.train_split}_{args.target}_{tag}_seed{args.seed}.json")
    atomic_write_json(path, report)
    if args.save_encoder:
        from robo_asym.networks.pretrained import encoder_payload

        meta = {k: report[k] for k in ("task", "train_split", "camera", "camera_fovy", "image_kind", "image_size",
                                       "driver", "frames", "extra_frames", "mix_policy", "mix_frames",
                                       "replay", "train_on", "updates", "augment", "aug_pad", "aug_rotate_deg",
                                       "aug_zoom", "aug_tilt_deg", "aug_colour_jitter", "target",
                                       "encoder_head", "readout",
                                       "encoder_channels", "feature_dim", "collect_s", "train_s", "seed", "revision")}
        meta["error_cm"] = {split: round(r["error_cm"], 2) for split, r in rows.items()}
        if args.readout == "keypoint":  # the calibration baked into its weights, for the card
            meta.update(nominal_camera=report["nominal_camera"], rest_z=report["rest_z"])
        payload = encoder_payload(probe.encoder, meta)  # written whole or not at all
        payload["readout"] = readout_payload(probe, norm, args.target)
        print(f"wrote the encoder to {atomic_write(args.save_encoder, lambda f: torch.save(payload, f))}")
    where = f"{args.replay}'s replay" if args.train_on == "replay" else args.train_split
    print(f"probe: trained on {where} ({args.frames + args.extra_frames} frames, {args.updates} updates, {tag}) "
          f"in {t_train:.0f} s; {args.target} position error (cm):")
    print_errors(rows, "tested on", "predicting the mean (cm)")
    print(f"wrote {path}")
    return report


#: Optional row fields (:func:`error_row`) and their column titles, shown when every row has them.
EXTRA_COLUMNS = (("median_cm", "median (cm)"), ("p90_cm", "90th percentile (cm)"),
                 ("bias_cm", "per-episode offset (cm)"), ("jitter_cm", "within-episode jitter (cm)"))


def print_errors(rows: dict, first: str, baseline: str) -> None:
    """The markdown table of ``{split: {"error_cm", "mean_baseline_cm", ...}}`` rows (with the
    :data:`EXTRA_COLUMNS` every row has)."""
    extra = [(k, title) for k, title in EXTRA_COLUMNS if all(k in r for r in rows.values())]
    print(f"| {first} | error (cm) |{''.join(f' {t} |' for _, t in extra)} {baseline} |")
    print("|---|---|" + "---|" * len(extra) + "---|")
    for split, r in rows.items():
        print(f"| {split} | {r['error_cm']:.1f} |{''.join(f' {r[k]:.1f} |' for k, _ in extra)} "
              f"{r['mean_baseline_cm']:.1f} |")


if __name__ == "__main__":
    main()
