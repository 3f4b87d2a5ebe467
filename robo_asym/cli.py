"""``robo-asym``: command-line entry point. Each subcommand validates its input before any expensive work."""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Sequence

#: Sphinx roles in docstrings (``:class:`~robo_asym.envs.EnvConfig```): shown as the name alone in --help.
_ROLE = re.compile(r":[a-z]+:`(~?)([^`]+)`")


def plain_help(doc: str | None) -> str:
    """A docstring as --help text: no RST double backticks, Sphinx roles as their plain names."""
    text = _ROLE.sub(lambda m: m.group(2).rsplit(".", 1)[-1] if m.group(1) else m.group(2), doc or "")
    return text.replace("``", "")


def _bench(args: argparse.Namespace) -> int:
    if args.what == "env":
        from robo_asym.bench.env_bench import main as bench_env
        from robo_asym.randomisation import get_split

        try:
            get_split(args.randomization)
        except ValueError as e:
            raise SystemExit(f"robo-asym bench env: error: --randomization: {e}") from None
        bench_env(task=args.task, json_path=args.json, seconds=args.seconds, image_size=args.image_size,
                  randomization=args.randomization)
        return 0
    raise SystemExit(f"unknown benchmark {args.what!r}; valid: env")


def _demo(args: argparse.Namespace) -> int:
    from robo_asym.demo import run_demo

    run_demo(out=args.out, task=args.task, episodes=args.episodes, seed=args.seed)
    return 0


def _export(args: argparse.Namespace) -> int:
    from robo_asym.deploy.export import compose_policy, export_policy

    try:
        crop = None
        if args.crop:
            try:
                crop = [int(v) for v in args.crop.split(",")]
            except ValueError as exc:
                raise ValueError(f"--crop must be X,Y,W,H in whole pixels, got {args.crop!r}") from exc
        if args.perception:
            path = compose_policy(args.perception, args.target, args.out, fmt=args.format, weights=args.weights,
                                  crop=crop)
        else:
            path = export_policy(args.target, args.out, fmt=args.format, weights=args.weights, crop=crop)
    except ValueError as exc:
        print(f"robo-asym export: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {path}")
    return 0


def view_file(path: str, environ=None) -> tuple[int, str]:
    """Open a recording in the rerun viewer, or explain how to view it elsewhere (no display here)."""
    import os
    import shutil
    from pathlib import Path

    environ = os.environ if environ is None else environ
    if not Path(path).is_file():
        return 2, f"robo-asym view: error: recording {path} does not exist"
    has_display = bool(environ.get("DISPLAY") or environ.get("WAYLAND_DISPLAY"))
    viewer = shutil.which("rerun")
    if has_display and viewer:
        import subprocess

        return subprocess.call([viewer, path]), ""
    reason = "no display (DISPLAY/WAYLAND_DISPLAY unset)" if not has_display else "the `rerun` viewer is not on PATH"
    return 0, (
        f"cannot open a viewer here: {reason}. To look at {path}:\n"
        f"  - copy it to a machine with a display and run `rerun {Path(path).name}` "
        "(pip install rerun-sdk==0.41.*), or\n"
        f"  - run `rerun --serve-web {path}` here and open the printed address in a browser, or\n"
        "  - drag the file onto the web viewer at rerun.io/viewer (same version as the file)."
    )


def _view(args: argparse.Namespace) -> int:
    code, msg = view_file(args.file)
    if msg:
        print(msg, file=sys.stderr if code else sys.stdout)
    return code


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="robo-asym", description=plain_help(__doc__),
                                epilog="robo-asym COMMAND --help shows a command's options and their defaults.")
    sub = p.add_subparsers(dest="command", required=True)

    from robo_asym.envs.tasks import TASKS

    b = sub.add_parser("bench", help="benchmarks: print a table and write JSON")
    b.add_argument("what", choices=["env"], help="what to benchmark")
    b.add_argument("--task", default="push", choices=sorted(TASKS))
    b.add_argument("--json", default=None, help="write the report here (JSON)")
    b.add_argument("--seconds", type=float, default=5.0, help="seconds per measurement")
    b.add_argument("--image-size", type=int, default=84)
    b.add_argument("--randomization", default="train",
                   help="the split our env is measured on (default train; heldout-photo: photo textures)")
    b.set_defaults(func=_bench)

    d = sub.add_parser("demo", help="the quick-start job on the default scene")
    d.add_argument("--out", default="runs/demo", help="output folder")
    d.add_argument("--task", default="push", choices=sorted(TASKS))
    d.add_argument("--episodes", type=int, default=2)
    d.add_argument("--seed", type=int, default=0)
    d.set_defaults(func=_demo)

    sub.add_parser("train", help="train a policy (robo-asym train --help)", add_help=False)
    sub.add_parser("eval", help="transfer evaluation, sweeps, recordings (robo-asym eval --help)", add_help=False)
    sub.add_parser("distill", help="DAgger from a privileged teacher (robo-asym distill --help)", add_help=False)
    sub.add_parser("sweep", help="several seeds and settings of a preset on Ray Tune, one table and figure "
                   "(robo-asym sweep --help; needs the ray extra)", add_help=False)

    x = sub.add_parser("export", help="write a self-contained deployable actor")
    x.add_argument("target", help="run directory or checkpoint")
    x.add_argument("--out", required=True, help="policy file to write (e.g. policy.pt)")
    x.add_argument("--crop", default=None, metavar="X,Y,W,H",
                   help="square box of the real camera's frame that matches the training view (pixels); "
                        "default: the centre square of whatever frame Policy.act gets")
    x.add_argument("--format", default="torchscript", choices=["torchscript", "onnx"])
    x.add_argument("--weights", default=None, choices=["online", "target"],
                   help="actor weights: the trained ones or their Polyak average (default: the run's eval_weights)")
    x.add_argument("--perception", default=None, metavar="ENCODER.pt",
                   help="compose a pixel policy: this perception module (encoder and read-out, from "
                        "eval/perception_probe.py --save-encoder, or the module of a composed policy file) "
                        "feeds the block's estimated position to the "
                        "target, a recurrent-percept run, in place of the simulator's")
    x.set_defaults(func=_export)

    v = sub.add_parser("view", help="open a rerun recording")
    v.add_argument("file", help=".rrd file")
    v.set_defaults(func=_view)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "train":
        from robo_asym.train.cli import train_main

        return train_main(argv[1:])
    if argv and argv[0] == "distill":
        from robo_asym.distill.cli import distill_main

        return distill_main(argv[1:])
    if argv and argv[0] == "eval":
        from robo_asym.evaluation.cli import eval_main

        return eval_main(argv[1:])
    if argv and argv[0] == "sweep":
        from robo_asym.distributed.sweep import sweep_main

        return sweep_main(argv[1:])
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    raise SystemExit(main())
