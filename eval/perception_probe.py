"""Perception probe: a fast proxy for transfer, minutes instead of a 2.5-hour policy run.

Trains the project's image encoder (the actor's ConvEncoder) with a linear head to regress the
block's position from camera images of one randomisation split, then reports the mean position
error (cm) on every split: a train-on x test-on table. A recipe (randomisation, augmentation,
image size, camera) whose encoder reads the block on unseen splits is a candidate for a policy
run; one that cannot is not. Choose with the `val` split; report heldout once.

    .venv/bin/python eval/perception_probe.py --train-split train --test-splits train,val,heldout,none \
        [--frames 3000] [--updates 2500] [--augment shift|shift+conv|none] [--image-size 84] \
        [--camera front] [--seed 0] [--json eval/results/probe_train.json]

Frames: each episode is reset (a new domain sample and block/goal layout), then driven by random
actions; frames are taken at steps 0, 5 and 10, so the gripper is in several places and sometimes
occludes or moves the block. Test frames use other env seeds than training frames. Not a test: it
prints a table and writes JSON (with seed, revision and machine).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

import robo_asym
from robo_asym.envs import EnvConfig
from robo_asym.io import atomic_write_json, git_revision, machine_info
from robo_asym.networks import init_weights_
from robo_asym.networks.encoders import ConvEncoder, random_conv, random_shift

AUGMENTS = ("shift", "shift+conv", "none")
FRAME_STEPS = (0, 5, 10)


def collect(env: EnvConfig, frames: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``frames`` (image uint8 (N, H, W, 3), block position float32 (N, 3)) from episodes seeded seed, seed+1..."""
    sim = robo_asym.make(env)
    rng = np.random.default_rng(seed)
    images, targets = [], []
    ep = 0
    try:
        while len(images) < frames:
            obs, _ = sim.reset(seed=seed + ep)
            ep += 1
            for t in range(FRAME_STEPS[-1] + 1):
                if t in FRAME_STEPS and len(images) < frames:
                    images.append(obs["image"])
                    targets.append(obs["achieved_goal"])
                if t < FRAME_STEPS[-1]:
                    obs, *_ = sim.step(rng.uniform(-1, 1, 4).astype(np.float32))
    finally:
        sim.close()
    return np.stack(images), np.stack(targets).astype(np.float32)


class Probe(nn.Module):
    """ConvEncoder (the actor's) + a linear head -> normalised block position."""

    def __init__(self, image_size: int) -> None:
        super().__init__()
        self.encoder = ConvEncoder((image_size, image_size, 3))
        self.head = nn.Linear(self.encoder.feature_dim, 3)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.head(self.encoder(images))


def train_probe(images: np.ndarray, targets: np.ndarray, args: argparse.Namespace) -> tuple[Probe, dict]:
    gen = torch.Generator().manual_seed(args.seed)
    probe = init_weights_(Probe(images.shape[1]), gen)
    opt = torch.optim.Adam(probe.parameters(), lr=1e-3)
    mean, std = targets.mean(0), targets.std(0) + 1e-6
    x = torch.from_numpy(images)
    y = torch.from_numpy((targets - mean) / std)
    for _ in range(args.updates):
        idx = torch.randint(0, len(x), (args.batch,), generator=gen)
        batch = x[idx]
        if args.augment != "none":
            batch = random_shift(batch, 4, gen)
        if args.augment == "shift+conv":
            batch = random_conv(batch, 0.5, gen)
        loss = (probe(batch) - y[idx]).pow(2).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    return probe.eval(), {"mean": mean, "std": std, "final_loss": float(loss.item())}


@torch.no_grad()
def error_cm(probe: Probe, norm: dict, images: np.ndarray, targets: np.ndarray) -> float:
    pred = torch.cat([probe(torch.from_numpy(images[i : i + 256])) for i in range(0, len(images), 256)])
    pos = pred.numpy() * norm["std"] + norm["mean"]
    return float(np.linalg.norm(pos - targets, axis=1).mean() * 100)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--task", default="push", choices=("push", "pick_and_place"))
    p.add_argument("--train-split", default="train")
    p.add_argument("--test-splits", default="train,val,heldout,none")
    p.add_argument("--frames", type=int, default=3000, help="training frames")
    p.add_argument("--test-frames", type=int, default=600, help="frames per test split")
    p.add_argument("--updates", type=int, default=2500)
    p.add_argument("--batch", type=int, default=64)
    p.add_argument("--augment", default="shift", choices=AUGMENTS)
    p.add_argument("--image-size", type=int, default=84)
    p.add_argument("--camera", default="front")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--torch-threads", type=int, default=2)
    p.add_argument("--json", default=None, help="default: eval/results/probe_<train split>_<augment>.json")
    args = p.parse_args(argv)
    for name in ("frames", "test_frames", "updates", "batch"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1")
    # every split and env option checked before any frame is rendered
    args.env = EnvConfig(task=args.task, randomization=args.train_split, image_size=args.image_size,
                         camera=args.camera)
    args.tests = [s.strip() for s in args.test_splits.split(",") if s.strip()]
    for split in args.tests:
        args.env.replace(randomization=split)
    return args


def main(argv: list[str] | None = None) -> dict:
    args = parse_args(argv)
    torch.set_num_threads(args.torch_threads)
    t0 = time.time()
    images, targets = collect(args.env, args.frames, seed=args.seed * 1_000_003)
    t_collect = time.time() - t0
    probe, norm = train_probe(images, targets, args)
    t_train = time.time() - t0 - t_collect
    rows = {}
    for split in args.tests:
        test_images, test_targets = collect(args.env.replace(randomization=split), args.test_frames,
                                            seed=10_000_000 + args.seed * 1_000_003)
        rows[split] = {"error_cm": error_cm(probe, norm, test_images, test_targets),
                       "mean_baseline_cm": float(np.linalg.norm(norm["mean"] - test_targets, axis=1).mean() * 100)}
    report = {
        "benchmark": "perception_probe", "task": args.task, "train_split": args.train_split,
        "augment": args.augment, "image_size": args.image_size, "camera": args.camera, "frames": args.frames,
        "test_frames": args.test_frames, "updates": args.updates, "batch": args.batch, "seed": args.seed,
        "final_loss": norm["final_loss"], "collect_s": t_collect, "train_s": t_train, "results": rows,
        "revision": git_revision(), "machine": machine_info(),
    }
    path = Path(args.json or f"eval/results/probe_{args.train_split}_{args.augment.replace('+', '-')}.json")
    atomic_write_json(path, report)
    print(f"probe: trained on {args.train_split} ({args.frames} frames, {args.updates} updates, {args.augment}) "
          f"in {t_train:.0f} s; block position error (cm):")
    print("| tested on | error (cm) | predicting the mean (cm) |\n|---|---|---|")
    for split, r in rows.items():
        print(f"| {split} | {r['error_cm']:.1f} | {r['mean_baseline_cm']:.1f} |")
    print(f"wrote {path}")
    return report


if __name__ == "__main__":
    main()
