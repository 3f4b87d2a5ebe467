"""``robo-asym distill``: DAgger from a privileged teacher into the image student (or a module student).

    robo-asym distill --teacher expert --task reach --out runs/reach-dagger [--preset NAME] [flags]
    robo-asym distill --teacher runs/reach-state --task reach --out runs/reach-dagger   (a state-actor run)
    robo-asym distill --resume runs/reach-dagger

Every :class:`~robo_asym.distill.DistillConfig` field is a flag (``--iterations``, ``--beta0``,
``--beta-decay``, ``--randomization``, ``--image-size``, the student's ``--actor``, ``--core`` ...).
``--preset`` takes the world, the student's architecture, the batch shape, ``eval_episodes``,
``eval_splits``, ``seed`` and ``device`` from a ``train/NAME.json`` preset.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated

import tyro

from robo_asym.algorithms.kinds import PERCEPT_ACTOR_KINDS
from robo_asym.config import available_presets, load_preset
from robo_asym.distill.config import DISTILL_AUX_WEIGHT, DistillConfig
from robo_asym.train.cli import defaults_shown, tyro_parse


@dataclasses.dataclass(frozen=True)
class _CliConfig:
    """Options of `robo-asym distill` beyond --teacher, --out and --preset."""

    distill: Annotated[DistillConfig, tyro.conf.OmitArgPrefixes]
    """The distillation's configuration (defaults from --preset)."""


HEADER = (
    "robo-asym distill --teacher expert|RUN_DIR --task T --out RUN_DIR [--preset NAME] [flags]\n"
    "  --teacher T      'expert' (the task's scripted controller) or the run directory of a trained state actor\n"
    "  --preset NAME    world, student architecture, batch shape and eval settings of a training preset:\n"
    "                   one of {presets} (train/NAME.json)\n"
    "  --out RUN_DIR    new run directory (refused if it exists and is not empty, unless --overwrite)\n"
    "  --resume RUN_DIR continue a distillation from its last finished iteration (exactly)\n"
    "  --overwrite      replace an existing --out directory\n"
    "  --no-progress    no per-iteration line\n"
    "  --splits-file F  add the randomisation splits of F (as in robo-asym train)\n"
)


def _split_run_args(argv: Sequence[str]) -> tuple[argparse.Namespace, list[str]]:
    p = argparse.ArgumentParser(prog="robo-asym distill", add_help=False)
    for flag in ("--teacher", "--preset", "--out", "--resume", "--splits-file"):
        p.add_argument(flag, default=None)
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("-h", "--help", action="store_true")
    return p.parse_known_args(list(argv))


def preset_base(name: str | None, percept_module: str = "") -> DistillConfig:
    """DistillConfig defaults, with a training preset's world, student, batch and eval settings (the
    student's auxiliary weight stays the distillation's own, DISTILL_AUX_WEIGHT; --aux-weight sets it).
    A percept preset's student (push-percept, pick-percept) needs ``percept_module``: it reads a module's
    estimate, never the simulator's block."""
    if name is None:
        return DistillConfig()
    p = load_preset(name)
    # only a percept preset's student needs its module to be valid; any other gets it with its actor, from tyro
    percept_module = percept_module if p.agent.actor in PERCEPT_ACTOR_KINDS else ""
    agent = dataclasses.replace(p.agent, aux_weight=DISTILL_AUX_WEIGHT)  # the RL weight is for the RL actor's loss
    return DistillConfig(env=p.env, agent=agent, batch_size=p.batch_size, seq_len=p.seq_len, burn_in=p.burn_in,
                         eval_episodes=p.eval_episodes, eval_splits=p.eval_splits, seed=p.seed, device=p.device,
                         torch_threads=p.torch_threads, percept_module=percept_module)


def _flag_value(args: Sequence[str], flag: str) -> str:
    """The value given to ``flag`` in ``args`` (``--flag V`` or ``--flag=V``; the last one wins), else ''."""
    value = ""
    for i, a in enumerate(args):
        name, eq, given = a.partition("=")
        if name.replace("_", "-") != flag:  # tyro takes --percept_module as well
            continue
        if eq:
            value = given
        elif i + 1 < len(args):
            value = args[i + 1]
    return value


def parse(argv: Sequence[str]) -> tuple[DistillConfig | None, argparse.Namespace]:
    """The run's config and its run arguments; ``ValueError`` for any bad input (nothing is built yet)."""
    run, rest = _split_run_args(argv)
    if run.splits_file:
        from robo_asym.randomisation import load_splits

        load_splits(run.splits_file)
    if run.resume and not run.help:
        if rest or run.preset or run.out:
            raise ValueError("--resume continues a distillation with its own config; besides the run directory it "
                             f"takes only --teacher (default: the run's own) and --no-progress, got {list(argv)}")
        return None, run
    # a percept preset's student is valid only with its module, so the base config is built with it (for
    # --help without one, a placeholder: the file is read only when a run starts)
    module = _flag_value(rest, "--percept-module") or ("FILE" if run.help else "")
    base = preset_base(run.preset, module)
    if run.help:
        print(HEADER.format(presets=", ".join(available_presets())))
        summary = (f"task {base.env.task}, {base.iterations} iterations of {base.episodes_per_iteration} episodes, "
                   f"student actor {base.agent.actor}")
        tyro_parse(_CliConfig, ["--help"], _CliConfig(distill=base), "robo-asym distill",
                   description=defaults_shown(run.preset, summary, "robo-asym distill"))
    if not run.teacher:
        raise ValueError("--teacher is required: 'expert' or the run directory of a trained state actor")
    if not run.out:
        raise ValueError("--out RUN_DIR is required")
    return tyro_parse(_CliConfig, rest, _CliConfig(distill=base), "robo-asym distill").distill, run


def distill_main(argv: Sequence[str]) -> int:
    try:
        cfg, run = parse(argv)  # --help exits here, before the distiller's imports
        from robo_asym.distill.dagger import Distiller

        if run.resume:
            distiller = Distiller(None, Path(run.resume), teacher=run.teacher, resume=True,
                                  progress=not run.no_progress)
        else:
            distiller = Distiller(cfg, Path(run.out), teacher=run.teacher, overwrite=run.overwrite,
                                  progress=not run.no_progress)
    except ValueError as exc:
        print(f"robo-asym distill: error: {exc}", file=sys.stderr)
        return 2
    try:
        summary = distiller.run()
    except KeyboardInterrupt:
        print(f"robo-asym distill: stopped; the last finished iteration's checkpoint is "
              f"{distiller.run_dir / 'checkpoints' / 'latest.pt'} (continue with --resume {distiller.run_dir})",
              file=sys.stderr)
        return 130
    evals = {k: v for k, v in summary.items() if k.startswith("eval/") and k.endswith("success_rate")}
    print(f"done: {summary['iterations']} iterations, {summary['env_steps']} env steps, {summary['updates']} "
          "updates, " + ", ".join(f"{k}={v:.2f}" for k, v in evals.items()))
    return 0
