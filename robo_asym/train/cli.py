"""``robo-asym train``: presets from ``train/*.json``, every TrainConfig/AgentConfig field a flag.

    robo-asym train --preset reach-pixels --critic state --out runs/reach
    robo-asym train --resume runs/reach [--total-steps N] [--time-limit-minutes M]

Agent fields are flags without a prefix (``--critic``, ``--actor``, ``--algo``, ``--gamma`` ...).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import difflib
import sys
import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any, Literal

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
    p.add_argument("--ray-address", default=None)
    p.add_argument("--stop-file", default=None)
    p.add_argument("-h", "--help", action="store_true")
    return p.parse_known_args(list(argv))


HEADER = (
    "robo-asym train --preset NAME --out RUN_DIR [flags]   |   robo-asym train --resume RUN_DIR\n"
    "  --preset NAME     one of {presets} (train/NAME.json)\n"
    "  --out RUN_DIR     new run directory (refused if it exists and is not empty, unless --overwrite)\n"
    "  --resume RUN_DIR  continue a run from RUN_DIR/checkpoints/latest.pt (only --total-steps,\n"
    "                    --time-limit-minutes and --device may change; the limit counts from this\n"
    "                    resume's start, and without the flag the run's last limit applies)\n"
    "  --overwrite       replace an existing --out directory\n"
    "  --no-progress     no progress line\n"
    "  --splits-file F   add the randomisation splits of F (JSON, the schema of assets/splits/splits.json);\n"
    "                    their names become valid in --randomization and --eval-splits, and the run\n"
    "                    stores their specs, so eval and --resume need no file\n"
    "  --ray-address A   with --collector ray: join this Ray cluster (auto or HOST:PORT); default: a\n"
    "                    local Ray for the run (--collector ray --num-envs K: K Ray actors collect)\n"
    "  --stop-file PATH  stop at the first episode boundary after PATH exists, with a checkpoint, as\n"
    "                    after a Ctrl-C (exit 130; also with --resume): a stop request from outside\n"
)


def defaults_shown(preset: str | None, summary: str, command: str = "robo-asym train") -> str:
    """The help's description: which defaults the field list shows (``summary``: the main ones, for the
    built-in defaults), and how to see a preset's."""
    if preset:
        shown = f"defaults shown: preset {preset!r} (train/{preset}.json)"
        other = f"{command} --preset NAME --help shows another preset's defaults"
    else:
        shown = f"defaults shown: no --preset given, so the built-in defaults ({summary})"
        other = f"{command} --preset NAME --help shows that preset's defaults"
    items = (textwrap.fill(t, width=80, initial_indent="- ", subsequent_indent="  ") for t in (shown, other))
    return "Every field below is a flag.\n" + "\n".join(items)


def _summary(cfg: TrainConfig) -> str:
    return (f"task {cfg.env.task}, {cfg.total_steps} env steps, critic {cfg.agent.critic}, "
            f"replay {cfg.replay_capacity} steps")


# ---------------------------------------------------------------------------------------------- tyro
class _UsageError(Exception):
    """A command-line error that tyro was about to draw as a box: the one line we print instead."""


def _flag(argument: Any) -> str:
    try:
        return argument.display_name()
    except AttributeError:  # tyro's private event payloads changed
        return "an argument"


def _leaf_flags(default: Any) -> list[str]:
    """The flags tyro makes of a config instance's leaf fields (nested configs' prefixes omitted)."""
    flags = []
    for f in dataclasses.fields(default):
        value = getattr(default, f.name)
        if dataclasses.is_dataclass(value):
            flags += _leaf_flags(value)
            continue
        name = f.name.replace("_", "-")
        flags += [f"--{name}", f"--no-{name}"] if isinstance(value, bool) else [f"--{name}"]
    return flags


def _with_flag_name(message: str, flags: Sequence[str]) -> str:
    """``total_steps must be ...`` (a config's own check) as ``--total-steps must be ...``."""
    head, sep, rest = message.partition(" ")
    flag = "--" + head.replace("_", "-")
    return f"{flag}{sep}{rest}" if sep and flag in flags else message


def _event_message(event: Any, flags: Sequence[str]) -> str | None:
    """One line for a tyro parse error event; None for kinds not known here (tyro then prints its own box,
    once, and exits 2)."""
    from types import SimpleNamespace

    from tyro import _errors

    # tyro's event classes are private: one renamed in a later tyro matches nothing (isinstance(x, ()) is False)
    ev = SimpleNamespace(**{name: getattr(_errors, name, ()) for name in (
        "InvalidChoice", "UnrecognizedArgs", "InstantiationFailure", "BadValue", "MissingArgs")})

    if isinstance(event, ev.InvalidChoice):
        return f"invalid value {event.value!r} for {_flag(event.argument)}; valid: {', '.join(event.choices)}"
    if isinstance(event, ev.UnrecognizedArgs):
        unknown = [t for t in event.tokens if t.startswith("-")] or list(event.tokens)
        close = sorted({m for t in unknown
                        for m in difflib.get_close_matches(t.split("=")[0], flags, n=2, cutoff=0.75)})
        return (f"unrecognized arguments: {' '.join(event.tokens)}"
                + (f"; did you mean {' or '.join(close)}?" if close else ""))
    if isinstance(event, ev.InstantiationFailure):
        if event.argument is None:
            return _with_flag_name(event.message, flags)
        metavar = getattr(getattr(event.argument, "lowered", None), "metavar", None)
        kind = f" ({metavar})" if metavar else ""
        return f"invalid value for {_flag(event.argument)}{kind}: {event.message}"
    if isinstance(event, ev.BadValue) and event.reason == "too_few_values":
        return f"{_flag(event.argument)} needs a value"
    if isinstance(event, ev.MissingArgs):
        return "missing " + ", ".join(_flag(a.arg) for a in event.missing_arguments)
    return None


@contextlib.contextmanager
def _one_line_errors(flags: Sequence[str]):
    """While tyro parses: a usage error raises ``_UsageError`` with one line instead of tyro's box.

    tyro's error hook is private (``tyro._errors``); without it tyro prints its own box, once."""
    try:
        from tyro import _errors
    except ImportError:
        yield
        return

    def hook(event: Any) -> None:
        message = _event_message(event, flags)
        if message is not None:
            raise _UsageError(message)

    with _errors.on_parse_error(hook):
        yield


def _registry():
    """tyro's constructors for our configs, with the registered randomisation splits as the choices of
    ``--randomization`` and ``--eval-splits`` (so ``--help`` lists them and a typo is refused with them)."""
    from tyro.constructors import ConstructorRegistry

    try:
        from tyro.constructors._struct_spec_dataclass import dataclass_rule
    except ImportError:  # a tyro without it: the configs' own checks still name the valid splits
        return None
    from robo_asym.randomisation import available_splits

    splits = tuple(available_splits())
    listed = ", ".join(splits)
    registry = ConstructorRegistry()

    def split_field(f):
        if f.name == "randomization" and isinstance(f.default, str) and f.default in splits:
            return dataclasses.replace(f, type=Literal[splits], helptext=(
                f"Randomisation split, one of: {listed} (assets/splits/splits.json; --splits-file adds more)."))
        if (f.name == "eval_splits" and isinstance(f.default, tuple)
                and all(isinstance(s, str) and s in splits for s in f.default)):
            doc = f.helptext() if callable(f.helptext) else f.helptext
            return dataclasses.replace(f, type=tuple[Literal[splits], ...],
                                       helptext=f"{doc or 'Randomisation splits.'} Valid: {listed}.")
        return f

    @registry.struct_rule
    def _splits_as_choices(info):
        if not (dataclasses.is_dataclass(info.type) and info.type.__module__.startswith("robo_asym.")):
            return None
        spec = dataclass_rule(info)
        if spec is None:
            return None
        fields = tuple(split_field(f) for f in spec.fields)
        return None if fields == spec.fields else dataclasses.replace(spec, fields=fields)

    return registry


def tyro_parse(cli_type: type, args: Sequence[str], default: Any, prog: str, description: str | None = None) -> Any:
    """``tyro.cli`` whose usage errors become one ``ValueError`` line (the caller prints it once and exits 2);
    ``--help`` prints tyro's help (``description`` above the fields) and exits 0."""
    flags = _leaf_flags(default)
    try:
        with _one_line_errors(flags):
            return tyro.cli(cli_type, args=list(args), default=default, prog=prog, registry=_registry(),
                            description=description)
    except _UsageError as exc:
        raise ValueError(f"{exc} (see {prog} --help)") from None


def _resume_args(rest: Sequence[str]) -> argparse.Namespace:
    """--resume's own flags; ``ValueError`` (one line, nothing printed here) for anything else."""
    p = argparse.ArgumentParser(prog="robo-asym train --resume RUN_DIR", add_help=False, exit_on_error=False)
    p.add_argument("--total-steps", type=int, default=None)
    p.add_argument("--time-limit-minutes", type=float, default=None)
    p.add_argument("--device", default=None)
    try:
        extra, unknown = p.parse_known_args(list(rest))
    except argparse.ArgumentError as exc:
        raise ValueError(str(exc)) from None
    if unknown:
        raise ValueError("--resume accepts only --total-steps, --time-limit-minutes and --device besides "
                         f"the run directory, got {list(rest)}")
    return extra


def parse(argv: Sequence[str]) -> tuple[TrainConfig | None, argparse.Namespace]:
    run_args, rest = _split_run_args(argv)
    if run_args.splits_file:
        from robo_asym.randomisation import load_splits

        load_splits(run_args.splits_file)
    if run_args.resume and run_args.preset:
        raise ValueError("--resume continues a run with its own config; do not pass --preset with it")
    base = load_preset(run_args.preset) if run_args.preset else TrainConfig()
    if run_args.help:
        print(HEADER.format(presets=", ".join(available_presets())))
        tyro_parse(_CliConfig, ["--help"], _CliConfig(train=base), "robo-asym train",
                   description=defaults_shown(run_args.preset, _summary(base)))
    if run_args.resume:
        extra = _resume_args(rest)
        if extra.total_steps is not None and extra.total_steps < 1:
            raise ValueError(f"--total-steps must be >= 1, got {extra.total_steps}")
        if extra.time_limit_minutes is not None and not extra.time_limit_minutes >= 0:
            raise ValueError(f"--time-limit-minutes must be >= 0 (0: none), got {extra.time_limit_minutes}")
        run_args.total_steps = extra.total_steps
        run_args.time_limit_minutes = extra.time_limit_minutes
        run_args.device = extra.device
        return None, run_args
    if run_args.ray_address is not None:
        from robo_asym.distributed.session import check_address

        check_address(run_args.ray_address)
    if not run_args.out:
        raise ValueError("--out RUN_DIR is required (or --resume RUN_DIR)")
    cfg = tyro_parse(_CliConfig, rest, _CliConfig(train=base), "robo-asym train").train
    if run_args.ray_address is not None and cfg.collector != "ray":
        raise ValueError("--ray-address needs --collector ray")
    if not isinstance(cfg.agent, AgentConfig):
        raise ValueError("agent config did not parse")
    return cfg, run_args


def train_main(argv: Sequence[str]) -> int:
    try:
        cfg, run = parse(argv)  # --help exits here, before the training loop's imports
        from robo_asym.train.loop import Trainer

        if run.resume:
            trainer = Trainer(None, Path(run.resume), resume=True, total_steps=run.total_steps,
                              time_limit_minutes=run.time_limit_minutes, device=run.device,
                              progress=not run.no_progress, ray_address=run.ray_address,
                              stop_file=run.stop_file)
        else:
            if not run.preset:
                print(f"robo-asym train: no --preset given: the TrainConfig defaults (task {cfg.task}, "
                      f"{cfg.total_steps} steps, critic {cfg.agent.critic}); presets: {available_presets()}",
                      file=sys.stderr)
            if cfg.collector == "ray":
                from robo_asym.distributed.session import require_ray

                require_ray()
            trainer = Trainer(cfg, Path(run.out), overwrite=run.overwrite, progress=not run.no_progress,
                              ray_address=run.ray_address, stop_file=run.stop_file)
    except (ValueError, ImportError) as exc:  # ImportError: an optional extra (ray) is missing
        print(f"robo-asym train: error: {exc}", file=sys.stderr)
        return 2
    from robo_asym.train.loop import TrainingStopped

    try:
        summary = trainer.run()
    except TrainingStopped as exc:
        print(f"robo-asym train: {exc}", file=sys.stderr)
        return exc.exit_code
    evals = {k: v for k, v in summary.items() if k.startswith("eval/") and k.endswith("success_rate")}
    print(f"done: {summary['env_steps']} env steps, {summary['updates']} updates, "
          + ", ".join(f"{k}={v:.2f}" for k, v in evals.items()))
    return 0
