"""Where a trained image policy's own features place the block, per split (not a test).

The perception probe (eval/perception_probe.py) trains a fresh encoder for minutes; this reads a run's
actor instead. Every image actor, RL or distilled, trains an auxiliary linear head that regresses the
block's position from its per-frame image features (a target only, never an input). Here that head
and the actor's encoder see fresh frames of each split, collected as the probe collects them, and the
mean distance between where they put the block and where it is comes out in cm: the policy's
perception, on train and off it, in one table comparable with the probe's.

    .venv/bin/python eval/policy_probe.py runs/bench/pick-pixels-s0 [--splits train,val] \
        [--frames 600] [--driver expert|random] [--weights online|target] [--replay RUN] \
        [--worst-png F] [--json F]

--replay RUN adds a row of the frames the policy met: held-out episodes of a saved replay (the probe's
--replay; usually the run's own). --worst-png F draws the 24 frames of the first row (the replay row when
there is one) that the policy misreads most, each with its error and where the head put the block against
where it is: a look at what the mean hides. Checkpoint files work too. The frames come from env seeds
the probe uses for its test frames. Only runs whose actor reads images and whose auxiliary head was
trained (aux_weight > 0) have an answer.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).parent))
from perception_probe import (  # noqa: E402
    DRIVERS,
    collect,
    error_row,
    print_errors,
    rendered_episodes,
    replay_file,
    replay_frames,
)

from robo_asym.io import atomic_write, atomic_write_json, git_revision, machine_info  # noqa: E402

TEST_SEED = 10_000_000  # the perception probe's test frames (seed 0)


@torch.no_grad()
def block_errors_cm(agent, images: np.ndarray, block: np.ndarray, weights: str = "online") -> np.ndarray:
    """Per-frame error vectors ``(N, 3)`` (cm): where the actor's encoder and the auxiliary head put the
    block in the ``(N, H, W, 3)`` images minus its positions ``(N, 3)``."""
    actor = agent.policy.actor if weights == "online" else agent.policy.actor_target
    pred = torch.cat([agent.learner.aux_head(actor.encoder(torch.from_numpy(images[i : i + 128]).to(agent.device)))
                      for i in range(0, len(images), 128)])
    norm = agent.policy.goal_norm
    pos = pred.float() * norm.std_f32 + norm.mean_f32  # the head regresses the normalised position (L_aux)
    return ((pos.cpu() - torch.as_tensor(block, dtype=torch.float32)) * 100).numpy()


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("run", help="a run directory or checkpoint whose actor reads images")
    p.add_argument("--splits", default="train,val", help="comma-separated randomisation splits")
    p.add_argument("--frames", type=int, default=600, help="frames per split")
    p.add_argument("--driver", default="expert", choices=DRIVERS, help="what moves the arm (as the probe's)")
    p.add_argument("--weights", default="online", choices=("online", "target"),
                   help="the actor whose encoder is read (the head trained on the online one's features)")
    p.add_argument("--replay", default=None, metavar="RUN_OR_FILE",
                   help="add a 'replay' row: held-out episodes of a saved replay (a run trained with --save-replay)")
    p.add_argument("--worst-png", default=None, metavar="FILE",
                   help="draw the 24 worst-read frames of the first row (the replay row when given)")
    p.add_argument("--cache", default=None, help="folder for the collected frames (the probe's cache works)")
    p.add_argument("--json", default=None, help="default: RUN/policy_probe.json (a checkpoint: beside it)")
    args = p.parse_args(argv)
    if args.frames < 1:
        p.error("--frames must be >= 1")
    from robo_asym.deploy.export import load_agent
    from robo_asym.randomisation import get_split

    splits = [s.strip() for s in args.splits.split(",") if s.strip()]
    try:
        for s in splits:
            get_split(s)
        agent, cfg, ckpt = load_agent(args.run)
    except (ValueError, FileNotFoundError) as exc:
        p.error(str(exc))
    if not agent.policy.actor.reads_image or agent.learner.aux_head is None:
        p.error(f"{args.run}: its actor ({cfg.agent.actor}, aux_weight {cfg.agent.aux_weight:g}) has no trained "
                "image features and auxiliary head to read")
    cache = Path(args.cache) if args.cache else None
    rows, frames = {}, {}
    if args.replay:
        try:
            args.replay = str(replay_file(args.replay))  # the file read, recorded in the JSON
            # seed 0, as the probe's: the same held-out frames as perception_probe.py --replay
            _, _, images, positions, episodes = replay_frames(Path(args.replay), 0, args.frames, 0,
                                                              cfg.env.image_size)
        except ValueError as exc:
            p.error(str(exc))
        errors = block_errors_cm(agent, images, positions[:, :3], args.weights)
        rows["replay"] = {**error_row(errors, episodes), "mean_baseline_cm": float(np.linalg.norm(
            positions[:, :3] - positions[:, :3].mean(0), axis=1).mean() * 100)}
        frames["replay"] = images, positions[:, :3], errors
    for split in splits:
        env = cfg.env.replace(randomization=split)
        images, positions = collect(env, args.frames, seed=TEST_SEED, cache=cache, driver=args.driver)
        errors = block_errors_cm(agent, images, positions[:, :3], args.weights)
        frames[split] = images, positions[:, :3], errors
        rows[split] = {**error_row(errors, rendered_episodes(len(images), args.driver)),
                       "mean_baseline_cm": float(np.linalg.norm(positions[:, :3] - positions[:, :3].mean(0),
                                                                axis=1).mean() * 100)}
    run = Path(args.run)
    path = Path(args.json) if args.json else (run if run.is_dir() else run.parent) / "policy_probe.json"
    report = {"benchmark": "policy_probe", "run": str(args.run), "checkpoint": str(ckpt.get("path", args.run)),
              "env_steps": ckpt.get("env_steps"), "task": cfg.env.task, "weights": args.weights,
              "driver": args.driver, "frames": args.frames, "replay": args.replay, "results": rows,
              "revision": git_revision(),
              "machine": machine_info()}
    atomic_write_json(path, report)
    print(f"{args.run} ({cfg.env.task}, {report['env_steps']} env steps, {args.weights} actor): block position "
          f"error of its own features (cm), {args.frames} frames per split, driver {args.driver}")
    print_errors(rows, "split", "predicting this split's mean (cm)")
    print(f"wrote {path}")
    if args.worst_png:
        first = next(iter(frames))
        print(f"wrote {worst_frames_png(args.worst_png, *frames[first], title=f'{args.run}: {first}')}")
    return report


def worst_frames_png(path: str | Path, images: np.ndarray, block: np.ndarray, errors: np.ndarray,
                     title: str, count: int = 24) -> Path:
    """A contact sheet of the ``count`` frames with the largest block errors: each image with its error and
    the true and read block positions (x, y in cm)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dist = np.linalg.norm(errors, axis=1)
    order = np.argsort(-dist)[:count]
    cols = 6
    rows = (len(order) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(2.2 * cols, 2.5 * rows), squeeze=False)
    for ax in axes.flat:
        ax.axis("off")
    for ax, k in zip(axes.flat, order):
        ax.imshow(images[k])
        true, read = block[k, :2] * 100, block[k, :2] * 100 + errors[k, :2]
        ax.set_title(f"{dist[k]:.1f} cm\ntrue {true[0]:.0f},{true[1]:.0f} read {read[0]:.0f},{read[1]:.0f}",
                     fontsize=7)
    fig.suptitle(f"{title}: the {len(order)} worst-read frames", fontsize=9)
    fig.tight_layout()
    out = Path(path)
    atomic_write(out, lambda f: fig.savefig(f, format="png", dpi=70))
    plt.close(fig)
    return out


if __name__ == "__main__":
    main()
