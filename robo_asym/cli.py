"""``robo-asym``: command-line entry point. Each subcommand validates its input before any expensive work."""

from __future__ import annotations

import argparse
import sys
from typing import Sequence


def _bench(args: argparse.Namespace) -> int:
    if args.what == "env":
        from robo_asym.bench.env_bench import main as bench_env

        bench_env(task=args.task, json_path=args.json, seconds=args.seconds, image_size=args.image_size)
        return 0
    raise SystemExit(f"unknown benchmark {args.what!r}; valid: env")


def _demo(args: argparse.Namespace) -> int:
    from robo_asym.demo import run_demo

    run_demo(out=args.out, task=args.task, episodes=args.episodes, seed=args.seed)
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="robo-asym", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)

    from robo_asym.envs.tasks import TASKS

    b = sub.add_parser("bench", help="benchmarks: print a table and write JSON")
    b.add_argument("what", choices=["env"], help="what to benchmark")
    b.add_argument("--task", default="push", choices=sorted(TASKS))
    b.add_argument("--json", default=None, help="write the report here (JSON)")
    b.add_argument("--seconds", type=float, default=5.0, help="seconds per measurement")
    b.add_argument("--image-size", type=int, default=84)
    b.set_defaults(func=_bench)

    d = sub.add_parser("demo", help="the quick-start job on the default scene")
    d.add_argument("--out", default="runs/demo", help="output folder")
    d.add_argument("--task", default="push", choices=sorted(TASKS))
    d.add_argument("--episodes", type=int, default=2)
    d.add_argument("--seed", type=int, default=0)
    d.set_defaults(func=_demo)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "train":
        from robo_asym.train.cli import train_main

        return train_main(argv[1:])
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    raise SystemExit(main())
