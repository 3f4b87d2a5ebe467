"""Learning benchmark: train a preset, evaluate the final policy, write JSON + a PNG learning curve.

    .venv/bin/python eval/learning_benchmark.py --preset reach-pixels --critic state --seed 0 \
        --out runs/bench/reach-pixels-state [--total-steps N] [--final-episodes 50] [--demo-episodes N] \
        [--demo-fraction F] [--bc-weight W] [--[no-]bc-q-filter] [--time-limit-minutes M] [--save-replay] \
        [--encoder-precision bfloat16] [--random-conv P]

    # continue a time-limited run (exact with --save-replay), then evaluate again:
    .venv/bin/python eval/learning_benchmark.py --preset push-pixels --resume runs/bench/NAME \
        [--time-limit-minutes M]

Not a test: it prints a table and writes RUN/benchmark.json and RUN/curve.png, and
eval/results/<name>.json.
"""

from __future__ import annotations

import argparse
import dataclasses
import io
import json
import time
from pathlib import Path

import robo_asym  # noqa: F401
from robo_asym.config import TrainConfig, load_preset
from robo_asym.evaluation import AgentPolicy, evaluate
from robo_asym.io import atomic_write, atomic_write_json, git_revision, machine_info
from robo_asym.train.loop import Trainer, read_metrics


def curve_png(rows: list[dict], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.2))
    for key in sorted({k for r in rows for k in r if k.startswith("eval/") and k.endswith("success_rate")}):
        pts = [(r["env_steps"], r[key]) for r in rows if key in r]
        ax.plot([p[0] for p in pts], [p[1] for p in pts], marker="o", label=key.split("/")[1])
    pts = [(r["env_steps"], r["rollout/success_rate"]) for r in rows if r.get("rollout/success_rate") is not None]
    ax.plot([p[0] for p in pts], [p[1] for p in pts], alpha=0.5, label="training episodes (with noise)")
    ax.set_xlabel("env steps")
    ax.set_ylabel("success rate")
    ax.set_ylim(0, 1.05)
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    atomic_write(path, lambda f: f.write(buf.getvalue()))


def new_run_config(args: argparse.Namespace) -> TrainConfig:
    """The preset with this command line's overrides (for a new run; a resumed one keeps its own)."""
    cfg = load_preset(args.preset)
    agent = cfg.agent
    if args.critic:
        agent = dataclasses.replace(agent, critic=args.critic)
    if args.bc_weight is not None:
        agent = dataclasses.replace(agent, bc_weight=args.bc_weight)
    if args.bc_q_filter is not None:
        agent = dataclasses.replace(agent, bc_q_filter=args.bc_q_filter)
    if args.actor:
        agent = dataclasses.replace(agent, actor=args.actor)
    if args.encoder_precision:
        agent = dataclasses.replace(agent, encoder_precision=args.encoder_precision)
    if args.random_conv is not None:
        agent = dataclasses.replace(agent, random_conv=args.random_conv)
    cfg = dataclasses.replace(cfg, seed=args.seed or 0, agent=agent, torch_threads=args.torch_threads,
                              total_steps=args.total_steps or cfg.total_steps)
    cfg = dataclasses.replace(cfg, time_limit_minutes=args.time_limit_minutes or 0.0, save_replay=args.save_replay)
    if args.demo_episodes is not None:
        cfg = dataclasses.replace(cfg, demo_episodes=args.demo_episodes)
    if args.demo_fraction is not None:
        cfg = dataclasses.replace(cfg, demo_fraction=args.demo_fraction)
    if args.eval_weights is not None:
        cfg = dataclasses.replace(cfg, eval_weights=args.eval_weights)
    return cfg


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--preset", required=True)
    p.add_argument("--critic", default=None)
    p.add_argument("--actor", default=None)
    p.add_argument("--encoder-precision", default=None, help="float32 (default) or bfloat16 conv stacks")
    p.add_argument("--random-conv", type=float, default=None,
                   help="probability of the random-convolution augmentation per sequence (Lee et al. 2020)")
    p.add_argument("--eval-weights", default=None,
                   help="actor weights of the in-run evaluations (online or target; default: the preset's)")
    p.add_argument("--seed", type=int, default=None, help="default 0; on --resume, the run's own")
    p.add_argument("--total-steps", type=int, default=None)
    p.add_argument("--torch-threads", type=int, default=0)
    p.add_argument("--demo-episodes", type=int, default=None, help="override the preset's demo_episodes")
    p.add_argument("--demo-fraction", type=float, default=None, help="override the preset's demo_fraction")
    p.add_argument("--bc-weight", type=float, default=None, help="override the preset's agent.bc_weight")
    p.add_argument("--bc-q-filter", action=argparse.BooleanOptionalAction, default=None,
                   help="override the preset's agent.bc_q_filter (Nair's Q-filter on the BC loss)")
    p.add_argument("--time-limit-minutes", type=float, default=None,
                   help="stop training after this long (0: none); on --resume the clock restarts, and "
                        "without this flag the run's own limit applies again")
    p.add_argument("--save-replay", action="store_true",
                   help="save the replay with every checkpoint so that --resume continues exactly")
    p.add_argument("--final-episodes", type=int, default=50)
    p.add_argument("--out", help="a new run directory")
    p.add_argument("--resume", help="continue this benchmark run with its own config and seed (--preset names it)")
    args = p.parse_args()
    if bool(args.out) == bool(args.resume):
        p.error("give exactly one of --out (a new run) and --resume RUN_DIR")
    if args.resume:
        changed = [f"--{k.replace('_', '-')}" for k in ("critic", "actor", "encoder_precision", "random_conv", "seed",
                                                          "total_steps", "demo_episodes", "demo_fraction", "bc_weight",
                                                          "bc_q_filter", "eval_weights")
                   if getattr(args, k) is not None]
        changed += ["--save-replay"] if args.save_replay else []
        if changed:
            p.error(f"--resume continues the run's own config; drop {' '.join(changed)}")
    out = Path(args.out or args.resume)
    revision = git_revision()  # the code the run starts with, not whatever is checked out when it ends
    segments = []
    if args.resume:
        previous = out / "benchmark.json"
        if previous.is_file():
            segments = json.loads(previous.read_text()).get("segments", [])
        load_preset(args.preset)  # only names the result here, but a typo should fail before training
        trainer = Trainer(None, out, resume=True, time_limit_minutes=args.time_limit_minutes, progress=False)
    else:
        trainer = Trainer(new_run_config(args), out, overwrite=True, progress=False)
    cfg, agent = trainer.cfg, trainer.cfg.agent
    start_steps = trainer.env_steps
    t0 = time.time()
    summary = trainer.run()
    train_s = time.time() - t0
    segments.append({"from_env_steps": start_steps, "to_env_steps": trainer.env_steps, "train_wall_s": train_s,
                     "updates": summary["updates"], "stopped_by": summary["stopped_by"], "revision": revision,
                     "machine": machine_info()})
    # Both actor weights on the same episodes; "final_eval" is the run's own eval_weights.
    by_weights = {w: {split: evaluate(AgentPolicy(trainer.agent, w), task=cfg.task, split=split,
                                      episodes=args.final_episodes, seed=50_000_000 + cfg.seed,
                                      image_size=cfg.image_size, camera=cfg.camera, obs_mode=cfg.obs_mode)
                      for split in ("train", "heldout")}
                  for w in ("online", "target")}
    final = by_weights[cfg.eval_weights]
    rows = read_metrics(out)
    demos = f"-demos{cfg.demo_episodes}" if cfg.demo_episodes else ""
    demos += f"-bc{agent.bc_weight:g}" if agent.bc_weight else ""
    demos += "-nofilter" if agent.bc_weight and not agent.bc_q_filter else ""
    demos += "-bf16" if agent.encoder_precision == "bfloat16" else ""
    demos += f"-rconv{agent.random_conv:g}" if agent.random_conv else ""
    name = f"{args.preset}-{agent.critic}-{agent.actor}{demos}-seed{cfg.seed}"
    report = {
        "benchmark": "learning", "name": name, "preset": args.preset, "seed": cfg.seed,
        "critic": agent.critic, "actor": agent.actor, "total_steps": cfg.total_steps,
        "demo_episodes": cfg.demo_episodes, "demo_fraction": cfg.demo_fraction,
        "bc_weight": agent.bc_weight, "bc_q_filter": agent.bc_q_filter, "config": cfg.to_dict(),
        "env_steps": trainer.env_steps, "stopped_by": summary["stopped_by"],
        "train_wall_s": sum(seg["train_wall_s"] for seg in segments), "segments": segments,
        "updates": summary["updates"],
        "updates_per_s": summary.get("throughput/updates_per_s"),
        "eval_weights": cfg.eval_weights, "final_eval": final, "final_eval_by_weights": by_weights,
        "curve": [{k: r[k] for k in r if k == "env_steps" or k.startswith("eval/")}
                  for r in rows if any(k.startswith("eval/") for k in r)],
        "revision": revision, "machine": machine_info(),
    }
    atomic_write_json(out / "benchmark.json", report)
    atomic_write_json(Path("eval/results") / f"{name}.json", report)
    curve_png(rows, out / "curve.png", name)
    curve_png(rows, Path("eval/results") / f"{name}.png", name)
    finals = "; ".join(f"{w}: " + ", ".join(f"{s} {r['success_rate']:.2f} [{r['ci95'][0]:.2f}, {r['ci95'][1]:.2f}]"
                                            for s, r in res.items()) for w, res in by_weights.items())
    print(f"{name}: {trainer.env_steps} of {cfg.total_steps} steps ({summary['stopped_by']}) in "
          f"{report['train_wall_s'] / 60:.1f} min over {len(segments)} segment(s), {summary['updates']} updates; "
          f"final {finals}")


if __name__ == "__main__":
    main()
