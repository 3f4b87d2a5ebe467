"""``robo-asym train``: presets from ``train/*.json``, every TrainConfig/AgentConfig field a flag.

    robo-asym train --preset reach-pixels --critic state --out runs/reach
    robo-asym train --resume runs/reach [--total-steps N] [--time-limit-minutes M]

Agent fields are flags without a prefix (``--critic``, ``--actor``, ``--algo``, ``--gamma`` ...).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any

import tyro

from robo_asym.algorithms.config import AgentConfig
from robo_asym.config import TrainConfig, available_presets, load_preset


@dataclasses.dataclass(frozen=True)
class _CliConfig:
    """Options of `robo-asym train` beyond the preset's config."""

    train: Annotated[TrainConfig, tyro.conf.OmitArgPrefixes]
    """The run's configuration (defaults come from --preset)."""


def _split_run_args(argv: Sequence[str]) -> tuple[argparse.Namespace, list[str]]:
    p = argparse.ArgumentParser(prog="robo-asym train", add_help=False)
    p.add_argument("--preset", default=None)
    p.add_argument("--out", default=None)
    p.add_argument("--resume", default=None)
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--splits-file", default=None)
    p.add_argument("-h", "--help", action="store_true")
    return p.parse_known_args(list(argv))


HEADER = (
    "robo-asym train --preset NAME --out RUN_DIR [flags]   |   robo-asym train --resume RUN_DIR\n"
    f"  --preset NAME     one of {available_presets()} (train/NAME.json)\n"
    "  --out RUN_DIR     new run directory (refused if it exists and is not empty, unless --overwrite)\n"
    "  --resume RUN_DIR  continue a run from RUN_DIR/checkpoints/latest.pt (only --total-steps,\n"
    "                    --time-limit-minutes and --device may change; the limit counts from this\n"
    "                    resume's start, and without the flag the run's last limit applies)\n"
    "  --overwrite       replace an existing --out directory\n"
    "  --no-progress     no progress line\n"
    "  --splits-file F   add the randomisation splits of F (JSON, the schema of assets/splits/splits.json);\n"
    "                    their names become valid in --randomization and --eval-splits, and the run\n"
    "                    stores their specs, so eval and --resume need no file\n"
    "Every field below is a flag; the preset supplies the defaults shown.\n"
)


def tyro_parse(cli_type: type, args: Sequence[str], default: Any, prog: str) -> Any:
    """``tyro.cli`` whose usage errors become one ValueError (the caller prints it and exits 2)."""
    try:
        return tyro.cli(cli_type, args=list(args), default=default, prog=prog)
    except SystemExit as exc:
        if exc.code not in (0, None):
            raise ValueError(f"invalid arguments: {' '.join(args)} (see {prog} --help)") from exc
        raise


def parse(argv: Sequence[str]) -> tuple[TrainConfig | None, argparse.Namespace]:
    run_args, rest = _split_run_args(argv)
    if run_args.splits_file:
        from robo_asym.randomisation import load_splits

        load_splits(run_args.splits_file)
    if run_args.resume and run_args.preset:
        raise ValueError("--resume continues a run with its own config; do not pass --preset with it")
    base = load_preset(run_args.preset) if run_args.preset else TrainConfig()
    if run_args.help:
        print(HEADER)
        tyro.cli(_CliConfig, args=["--help"], default=_CliConfig(train=base), prog="robo-asym train")
    if run_args.resume:
        p = argparse.ArgumentParser(prog="robo-asym train --resume RUN_DIR")
        p.add_argument("--total-steps", type=int, default=None)
        p.add_argument("--time-limit-minutes", type=float, default=None)
        p.add_argument("--device", default=None)
        try:
            extra = p.parse_args(rest)
        except SystemExit as exc:
            raise ValueError("--resume accepts only --total-steps, --time-limit-minutes and --device besides "
                             f"the run directory, got {rest}") from exc
        if extra.total_steps is not None and extra.total_steps < 1:
            raise ValueError(f"--total-steps must be >= 1, got {extra.total_steps}")
        if extra.time_limit_minutes is not None and not extra.time_limit_minutes >= 0:
            raise ValueError(f"--time-limit-minutes must be >= 0 (0: none), got {extra.time_limit_minutes}")
        run_args.total_steps = extra.total_steps
        run_args.time_limit_minutes = extra.time_limit_minutes
        run_args.device = extra.device
        return None, run_args
    if not run_args.out:
        raise ValueError("--out RUN_DIR is required (or --resume RUN_DIR)")
    cfg = tyro_parse(_CliConfig, rest, _CliConfig(train=base), "robo-asym train").train
    if not isinstance(cfg.agent, AgentConfig):
        raise ValueError("agent config did not parse")
    return cfg, run_args


def train_main(argv: Sequence[str]) -> int:
    from robo_asym.train.loop import Trainer, TrainingStopped

    try:
        cfg, run = parse(argv)
        if run.resume:
            trainer = Trainer(None, Path(run.resume), resume=True, total_steps=run.total_steps,
                              time_limit_minutes=run.time_limit_minutes, device=run.device,
                              progress=not run.no_progress)
        else:
            if not run.preset:
                print(f"robo-asym train: no --preset given: the TrainConfig defaults (task {cfg.task}, "
                      f"{cfg.total_steps} steps, critic {cfg.agent.critic}); presets: {available_presets()}",
                      file=sys.stderr)
            trainer = Trainer(cfg, Path(run.out), overwrite=run.overwrite, progress=not run.no_progress)
    except ValueError as exc:
        print(f"robo-asym train: error: {exc}", file=sys.stderr)
        return 2
    try:
        summary = trainer.run()
    except TrainingStopped as exc:
        print(f"robo-asym train: {exc}", file=sys.stderr)
        return exc.exit_code
    evals = {k: v for k, v in summary.items() if k.startswith("eval/") and k.endswith("success_rate")}
    print(f"done: {summary['env_steps']} env steps, {summary['updates']} updates, "
          + ", ".join(f"{k}={v:.2f}" for k, v in evals.items()))
    return 0
