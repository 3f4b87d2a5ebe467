"""Learning benchmark: train a preset, evaluate the final policy, write JSON + a PNG learning curve.

    .venv/bin/python eval/learning_benchmark.py --preset reach-pixels --critic state --seed 0 \
        --out runs/bench/reach-pixels-state [--final-episodes 50] [any robo-asym train flag ...]

    # continue a time-limited run (exact with --save-replay), then evaluate again:
    .venv/bin/python eval/learning_benchmark.py --preset push-pixels --resume runs/bench/NAME \
        [--time-limit-minutes M] [--total-steps N] [--device cpu]

The flags after the benchmark's own (--final-episodes) are parsed by robo-asym train's parser, so
every TrainConfig / AgentConfig field is a flag here too, with the same names and checks. An
existing --out directory is replaced (benchmarks rerun from scratch).

Not a test: it prints a table and writes RUN/benchmark.json and RUN/curve.png, and
eval/results/<name>.json. A sitting stopped early (Ctrl-C, or a non-finite loss) still records its
segment (steps, wall time, revision, machine) in RUN/benchmark.json, marked partial, so that the
sittings of a resumed run all count; the final evaluation waits for a sitting that ends normally.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import robo_asym  # noqa: F401
from robo_asym.config import TrainConfig, load_preset
from robo_asym.evaluation import evaluate
from robo_asym.evaluation.report import curve_chart, run_label, task_label
from robo_asym.io import atomic_write_json, git_revision, machine_info
from robo_asym.train.checkpoint import load_checkpoint
from robo_asym.train.cli import parse as parse_train_args
from robo_asym.train.loop import Trainer, TrainingStopped, eval_setup, read_metrics


def curve_lines(rows: list[dict], config: dict) -> list[dict]:
    """The lines of a run's learning curve (for ``curve_chart``): the in-run evaluation per split, with
    the run's ``eval_episodes`` for its Wilson band, and the training episodes' success (exploration noise on)."""
    episodes = config.get("eval_episodes")
    lines = []
    keys = sorted({k for r in rows for k in r if k.startswith("eval/") and k.endswith("/success_rate")},
                  key=lambda k: (k != "eval/train/success_rate", k))
    for i, key in enumerate(keys):
        lines.append({"label": f"{key.split('/')[1]} split: in-run evaluation ({episodes} episodes)",
                      "points": [(r["env_steps"], r[key]) for r in rows if key in r], "episodes": episodes,
                      "color": f"C{i}", "style": ("-", "--", ":", "-.")[i % 4]})
    train = [(r["env_steps"], r["rollout/success_rate"]) for r in rows if r.get("rollout/success_rate") is not None]
    if train:
        lines.append({"label": "training episodes (exploration noise on; mean of the last 100)", "points": train,
                      "color": "grey", "marker": None, "alpha": 0.6})
    return lines


def curve_png(rows: list[dict], path: Path, config: dict, preset: str | None = None) -> dict:
    """A run's learning curve: ``rows`` from its metrics.jsonl, ``config`` its ``TrainConfig.to_dict()``."""
    title = (f"{task_label(config, preset)}: {run_label(config, actor=True)}\n"
             f"success rate during training (shaded: 95% Wilson interval of each evaluation)")
    return curve_chart(curve_lines(rows, config), path, title)


def parse_args(argv: list[str]) -> tuple[argparse.Namespace, TrainConfig | None, argparse.Namespace]:
    """Benchmark flags, then everything else through ``robo-asym train``'s own parser (the same flags,
    defaults and validation): (benchmark args, the new run's config or None on --resume, run args)."""
    p = argparse.ArgumentParser(prog="eval/learning_benchmark.py", add_help=False)
    p.add_argument("--final-episodes", type=int, default=50, help="final evaluation episodes per split and weights")
    p.add_argument("--preset", default=None)
    p.add_argument("--result-name", default=None,
                   help="name of eval/results/NAME.{json,png} (default: from preset, critic, recipe and seed; a "
                        "resumed run keeps its own), so that runs on other splits do not overwrite older results")
    p.add_argument("-h", "--help", action="store_true")
    bench, rest = p.parse_known_args(argv)
    resuming = "--resume" in rest or any(a.startswith("--resume=") for a in rest)
    if bench.help:
        print(__doc__)
        print("  --final-episodes N   final evaluation episodes per split and weights (default 50)\n"
              "Every other flag is robo-asym train's (robo-asym train --help lists them).")
        raise SystemExit(0)
    if bench.final_episodes < 1:
        raise ValueError(f"--final-episodes must be >= 1, got {bench.final_episodes}")
    if not bench.preset:
        raise ValueError("--preset NAME is required (with --resume too): it names the benchmark result")
    if resuming:
        load_preset(bench.preset)  # only names the result here, but a typo should fail before training
    cfg, run = parse_train_args(rest if resuming else ["--preset", bench.preset, *rest])
    run.preset = bench.preset
    return bench, cfg, run


def main(argv: list[str] | None = None) -> int:
    import sys

    try:
        bench, cfg, run = parse_args(sys.argv[1:] if argv is None else argv)
    except ValueError as exc:
        print(f"learning_benchmark: error: {exc}", file=sys.stderr)
        return 2
    args = argparse.Namespace(preset=run.preset, final_episodes=bench.final_episodes, out=run.out,
                              resume=run.resume, result_name=bench.result_name)
    out = Path(args.out or args.resume)
    revision = git_revision()  # the code the run starts with, not whatever is checked out when it ends
    try:
        trainer, summary, segments = train_segment(cfg, run, out, revision, args.result_name)
    except TrainingStopped as exc:
        print(f"learning_benchmark: {exc}; its segment is in {out / 'benchmark.json'} (partial: no final "
              "evaluation)", file=sys.stderr)
        return exc.exit_code
    report(trainer, summary, segments, args, out, revision)
    return 0


def train_segment(cfg: TrainConfig | None, run: argparse.Namespace, out: Path, revision: str,
                  result_name: str | None = None) -> tuple[Trainer, dict, list[dict]]:
    """Train (a new run, or the next sitting of a resumed one): the trainer, its summary, all segments."""
    segments: list[dict] = []
    previous = out / "benchmark.json"
    if run.resume:
        if previous.is_file():
            segments = json.loads(previous.read_text()).get("segments", [])
        trainer = Trainer(None, out, resume=True, total_steps=run.total_steps,
                          time_limit_minutes=run.time_limit_minutes, device=run.device, progress=False)
    else:
        trainer = Trainer(cfg, out, overwrite=True, progress=False)
    start_steps = trainer.env_steps
    t0 = time.time()
    try:
        summary = trainer.run()
    except TrainingStopped:
        # What the next sitting resumes from is the last checkpoint: its steps and updates end this segment
        # (a second Ctrl-C loses the work after it, which the wall time still includes).
        ckpt = load_checkpoint(trainer.latest_path) if trainer.latest_path.is_file() else None
        end = {"to_env_steps": ckpt["env_steps"] if ckpt else start_steps,
               "updates": ckpt["agent"]["num_updates"] if ckpt and "num_updates" in ckpt["agent"] else None}
        segments.append({"from_env_steps": start_steps, **end, "train_wall_s": time.time() - t0,
                         "stopped_by": "interrupted", "revision": revision, "machine": machine_info()})
        kept = json.loads(previous.read_text()) if run.resume and previous.is_file() else {}
        named = {"name": result_name} if result_name and "name" not in kept else {}
        atomic_write_json(previous, {**kept, **named, "benchmark": "learning", "preset": run.preset,
                                     "partial": True, "segments": segments})
        raise
    segments.append({"from_env_steps": start_steps, "to_env_steps": trainer.env_steps,
                     "train_wall_s": time.time() - t0, "updates": summary["updates"],
                     "stopped_by": summary["stopped_by"], "revision": revision, "machine": machine_info()})
    return trainer, summary, segments


def report(trainer: Trainer, summary: dict, segments: list[dict], args: argparse.Namespace, out: Path,
           revision: str) -> None:
    """Final evaluation with both actor weights; benchmark.json, the curve, and a printed line."""
    cfg, agent = trainer.cfg, trainer.cfg.agent
    # Both actor weights on the same episodes, on the run's own eval_splits (choose recipes on val: heldout
    # splits are for the final report only); "final_eval" is the run's own eval_weights.
    by_weights = {w: {split: evaluate(*eval_setup(trainer.agent, cfg, split, w, trainer.perception),
                                      episodes=args.final_episodes, seed=50_000_000 + cfg.seed)
                      for split in cfg.eval_splits}
                  for w in ("online", "target")}
    final = by_weights[cfg.eval_weights]
    rows = read_metrics(out)
    demos = f"-demos{cfg.demo_episodes}" if cfg.demo_episodes else ""
    demos += f"-bc{agent.bc_weight:g}" if agent.bc_weight else ""
    demos += "-nofilter" if agent.bc_weight and not agent.bc_q_filter else ""
    demos += "-bf16" if agent.encoder_precision == "bfloat16" else ""
    demos += f"-rconv{agent.random_conv:g}" if agent.random_conv else ""
    demos += "-initenc" if cfg.init_encoder else ""  # never the same file as the run it is compared with
    demos += "-frozen" if agent.freeze_encoder else ""
    demos += "-initactor" if cfg.init_actor else ""  # a fine-tune never overwrites the run it starts from
    demos += f"-cwarm{cfg.critic_warmup_updates}" if cfg.critic_warmup_updates else ""
    demos += f"-pbias{cfg.env.percept_bias_cm:g}" if cfg.env.percept_bias_cm else ""
    demos += f"-pnoise{cfg.env.percept_noise_cm:g}" if cfg.env.percept_noise_cm else ""
    demos += f"-module-{Path(cfg.percept_module).stem}" if cfg.percept_module else ""
    split = cfg.env.split.name
    demos += f"-rand-{split}" if split != "train" else ""  # runs on another training split never share a file
    name = f"{args.preset}-{agent.critic}-{agent.actor}{demos}-seed{cfg.seed}"
    previous = out / "benchmark.json"
    given = json.loads(previous.read_text()).get("name") if args.resume and previous.is_file() else None
    if given:  # a resumed run keeps the name it was given (a partial first sitting's --result-name too)
        name = given
    elif args.result_name:
        name = args.result_name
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
    curve_png(rows, out / "curve.png", report["config"], args.preset)
    curve_png(rows, Path("eval/results") / f"{name}.png", report["config"], args.preset)
    finals = "; ".join(f"{w}: " + ", ".join(f"{s} {r['success_rate']:.2f} [{r['ci95'][0]:.2f}, {r['ci95'][1]:.2f}]"
                                            for s, r in res.items()) for w, res in by_weights.items())
    print(f"{name}: {trainer.env_steps} of {cfg.total_steps} steps ({summary['stopped_by']}) in "
          f"{report['train_wall_s'] / 60:.1f} min over {len(segments)} segment(s), {summary['updates']} updates; "
          f"final {finals}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
