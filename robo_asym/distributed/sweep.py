"""``robo-asym sweep``: several seeds (and settings) of one preset on Ray Tune, one ordinary
``train`` run directory per trial, then one table and one figure across seeds.

    robo-asym sweep --preset reach-pixels --seeds 0,1,2 --grid critic=state,history-state \\
        --out runs/sweeps/reach [--ray-address auto] [--cpus-per-trial 1] [--gpus-per-trial 0] \\
        [-- --total-steps 20000 ...]           # anything after -- goes to every trial's train
    robo-asym sweep --resume runs/sweeps/reach  # after an interruption: finished trials stay,
                                                # interrupted ones resume from their checkpoint
    robo-asym sweep --report runs/sweeps/reach  # the table and figure again, from the runs alone
    robo-asym sweep --serial ...                # no Ray: one trial after another in this process

``--serial`` runs the trials in this process, seed by seed (the first seed of every configuration, then
the second, ...), so that a sweep cut short still compares every configuration. Ctrl-C there is a
trial's own: it finishes the episode in flight and checkpoints (exactly resumable with ``--save-replay``),
and the sweep exits 130; ``--resume DIR --serial`` continues it. Under Ray the same holds: a Ctrl-C
writes ``OUT/stop-requested``, every running trial (its own process, on any node that shares ``--out``)
finishes its episode and checkpoints, trials not yet started wait, and the sweep exits 130; a second
Ctrl-C stops at once, and the trials then resume from their last scheduled checkpoint.

Layout of ``--out``: ``sweep_spec.json`` (the spec), ``runs/<trial>/`` (train run directories),
``tune/`` (Ray Tune's experiment state), ``sweep.md`` / ``sweep.json`` report and ``sweep.png``.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import re
import signal
import sys
import threading
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from robo_asym.evaluation.core import RATE_EVENTS, t_interval
from robo_asym.io import atomic_write, atomic_write_json, atomic_write_text, git_revision, machine_info

SPEC_FILE = "sweep_spec.json"
TUNE_NAME = "tune"
STOP_FILE = "stop-requested"

@dataclass(frozen=True)
class Trial:
    name: str
    """``critic=state seed=0``: the grid values that make this trial."""
    values: dict[str, str]
    argv: list[str]
    """``robo-asym train`` arguments, without ``--out``."""


@dataclass(frozen=True)
class SweepSpec:
    preset: str
    seeds: list[int]
    grid: dict[str, list[str]] = field(default_factory=dict)
    train_args: list[str] = field(default_factory=list)
    cpus_per_trial: float = 1.0
    gpus_per_trial: float = 0.0

    def trials(self) -> list[Trial]:
        keys = list(self.grid)
        out = []
        for combo in itertools.product(*(self.grid[k] for k in keys)):
            for seed in self.seeds:
                values = {**dict(zip(keys, combo)), "seed": str(seed)}
                argv = ["--preset", self.preset, *self.train_args, "--seed", str(seed)]
                for k, v in zip(keys, combo):
                    argv += [f"--{k.replace('_', '-')}", v]
                out.append(Trial(" ".join(f"{k}={v}" for k, v in values.items()), values, argv))
        return out


PATH_FLAGS = ("--splits-file", "--init-actor", "--init-encoder")
"""Train flags that name a file or run: made absolute in the spec, so that a trial reads the same file
whatever its worker's directory (a joined cluster's workers do not start in the driver's)."""


def _is_path_flag(flag: str) -> bool:
    return flag.startswith("--") and flag.replace("_", "-") in PATH_FLAGS


def absolute_paths(train_args: Sequence[str]) -> list[str]:
    """``train_args`` with the value of every :data:`PATH_FLAGS` flag (``--flag V`` or ``--flag=V``, dashes or
    underscores) made absolute against this directory (not following links); empty values (no file) stay."""
    out, args = [], list(train_args)
    for i, arg in enumerate(args):
        flag, eq, value = arg.partition("=")
        if _is_path_flag(flag) and eq and value:
            arg = f"{flag}={os.path.abspath(value)}"
        elif i > 0 and _is_path_flag(args[i - 1]) and arg and not arg.startswith("--"):
            arg = os.path.abspath(arg)
        out.append(arg)
    return out


def absolute_grid(grid: dict[str, list[str]]) -> dict[str, list[str]]:
    """``grid`` with the values of path fields (``init_encoder=a.pt,b.pt``) made absolute, as in
    :func:`absolute_paths`."""
    return {k: [os.path.abspath(v) if _is_path_flag(f"--{k}") and v else v for v in vals] for k, vals in grid.items()}


def trial_dir(out: Path, trial: Trial) -> Path:
    return out / "runs" / re.sub(r"[^A-Za-z0-9.+-]+", "_", "_".join(f"{k}-{v}" for k, v in trial.values.items()))


def parse_grid(items: Sequence[str]) -> dict[str, list[str]]:
    """``["critic=state,history-state", ...]`` -> ``{"critic": ["state", "history-state"]}``."""
    grid: dict[str, list[str]] = {}
    for item in items:
        key, sep, vals = item.partition("=")
        values = [v for v in vals.split(",") if v]
        if not sep or not key or not values:
            raise ValueError(f"--grid takes FIELD=V1,V2,... (e.g. critic=state,history-state), got {item!r}")
        key = key.lstrip("-").replace("-", "_")
        if key == "seed":
            raise ValueError("give seeds with --seeds, not --grid seed=...")
        if key in grid:
            raise ValueError(f"--grid names {key!r} twice")
        grid[key] = values
    return grid


def parse_seeds(text: str) -> list[int]:
    try:
        seeds = [int(s) for s in text.split(",") if s.strip()]
    except ValueError as exc:
        raise ValueError(f"--seeds takes comma-separated integers (e.g. 0,1,2), got {text!r}") from exc
    if not seeds or len(set(seeds)) != len(seeds):
        raise ValueError(f"--seeds needs one or more distinct seeds, got {text!r}")
    return seeds


def validate(spec: SweepSpec) -> None:
    """Every trial's train arguments parse (bad fields and values are refused before Ray starts)."""
    from robo_asym.config import available_presets
    from robo_asym.train.cli import parse

    if spec.preset not in available_presets():
        raise ValueError(f"unknown preset {spec.preset!r}; valid: {available_presets()}")
    if spec.cpus_per_trial <= 0 or spec.gpus_per_trial < 0:
        raise ValueError(f"--cpus-per-trial must be > 0 and --gpus-per-trial >= 0, got "
                         f"{spec.cpus_per_trial} and {spec.gpus_per_trial}")
    for trial in spec.trials():
        try:
            parse([*trial.argv, "--out", "unused"])
        except ValueError as exc:
            raise ValueError(f"trial {trial.name!r}: {exc}") from exc


# ---------------------------------------------------------------------------------------------- trials
def run_trial(argv: list[str], run_dir: str, stop_file: str | None = None) -> dict[str, Any]:
    """One trial: a finished run is kept, an interrupted one resumed from its checkpoint, else started.
    Once ``stop_file`` exists (the sweep's Ctrl-C) an unfinished trial does not start, and a running one
    stops at its next episode boundary with a checkpoint (``train --stop-file``)."""
    from robo_asym.train.cli import train_main

    d = Path(run_dir)
    summary = _summary(d)
    if summary is None or summary["final"].get("stopped_by") != "total_steps":
        if stop_file is not None and Path(stop_file).exists():
            raise TrialUnfinished(f"the sweep was interrupted before {d} started", interrupted=True)
        stop = ["--stop-file", stop_file] if stop_file is not None else []
        if (d / "checkpoints" / "latest.pt").is_file():
            code = train_main(["--resume", str(d), "--no-progress", *stop])
        else:
            code = train_main([*argv, "--out", str(d), "--overwrite", "--no-progress", *stop])
        if code == 130:
            raise TrialUnfinished(f"train was interrupted in {d}", interrupted=True)
        if code != 0:
            raise RuntimeError(f"train exited with status {code} in {d}")
        summary = _summary(d)
        stopped_by = (summary or {}).get("final", {}).get("stopped_by")
        if stopped_by != "total_steps":
            # a time limit (or other early stop) is not a finished trial: Tune must record it as not done,
            # so that ``--resume`` (``resume_errored``) continues it instead of keeping it as finished
            raise TrialUnfinished(f"train stopped by {stopped_by} before total_steps in {d}")
    final = summary["final"] if summary else {}
    return {k: v for k, v in final.items() if isinstance(v, (int, float))}


class TrialUnfinished(RuntimeError):
    """A trial's run stopped before ``total_steps`` (Ctrl-C, ``--time-limit-minutes``): resumable, not failed."""

    def __init__(self, message: str, interrupted: bool = False) -> None:
        super().__init__(message)
        self.interrupted = interrupted


def _is_unfinished(error: BaseException) -> bool:
    """Tune hands back the trial's exception wrapped (``RayTaskError(TrialUnfinished)``); match either form."""
    return isinstance(error, TrialUnfinished) or TrialUnfinished.__name__ in str(error)


def _trainable(config: dict[str, Any]) -> None:
    """Tune's function trainable: ``config["trial"]`` holds one trial's train arguments and run directory."""
    from ray import tune

    trial = config["trial"]
    # the stop file is found from the run directory (OUT/runs/<trial>), so that trials restored from a
    # sweep started before it existed watch it too (Tuner.restore keeps the saved trial configs)
    tune.report(run_trial(trial["argv"], trial["run_dir"], str(Path(trial["run_dir"]).parents[1] / STOP_FILE)))


def _summary(run_dir: Path) -> dict[str, Any] | None:
    path = run_dir / "summary.json"
    return json.loads(path.read_text()) if path.is_file() else None


def run_sweep(spec: SweepSpec, out: Path, *, address: str | None = None, resume: bool = False) -> dict[str, Any]:
    """Run (or resume) every trial on Ray Tune, then write the report."""
    from robo_asym.distributed.session import ray_session

    out = out.resolve()
    trials = spec.trials()
    from ray import tune

    param = {"trial": tune.grid_search([{"name": t.name, "argv": t.argv, "run_dir": str(trial_dir(out, t))}
                                    for t in trials])}
    # trials keep their worker's working directory (Tune would move them into its own); the spec's paths
    # are absolute (absolute_paths) and this variable reaches a joined cluster's workers (WORKER_ENV_KEYS)
    os.environ["RAY_CHDIR_TO_TRIAL_DIR"] = "0"
    with ray_session(address), _SweepStop(out / STOP_FILE):
        wrapped = tune.with_resources(_trainable, {"cpu": spec.cpus_per_trial, "gpu": spec.gpus_per_trial})
        path = out / TUNE_NAME
        if resume and tune.Tuner.can_restore(str(path)):
            tuner = tune.Tuner.restore(str(path), trainable=wrapped, resume_unfinished=True, resume_errored=True,
                                       param_space=param)
        else:
            tuner = tune.Tuner(wrapped, param_space=param, run_config=tune.RunConfig(
                name=TUNE_NAME, storage_path=str(out), verbose=0,
                failure_config=tune.FailureConfig(max_failures=0)))
        grid = tuner.fit()
        errors = [str(r.error) for r in grid if r.error is not None and not _is_unfinished(r.error)]
    report = write_report(out)
    if errors:
        raise RuntimeError(f"{len(errors)} trial(s) failed (resume with robo-asym sweep --resume {out}): "
                           + "; ".join(errors))
    return _finished_or_interrupted(report, f"robo-asym sweep --resume {out}")


class _SweepStop:
    """A Ctrl-C on a Ray sweep's driver: the first writes the stop file that every trial watches
    (:func:`run_trial`) and restores the previous handler, so that a second raises ``KeyboardInterrupt``
    at once. Tune's own Ctrl-C handling (off while this is entered) would instead stop the trial actors
    after a grace period of 10 s wherever their runs are, or let short ones finish. A stop file left by an
    earlier sitting is removed on entry, and this one on exit."""

    _TUNE_SIGINT = "TUNE_DISABLE_SIGINT_HANDLER"

    def __init__(self, path: Path) -> None:
        self.path = path
        self._previous: Any = None
        self._tune_setting: str | None = None

    def __enter__(self) -> _SweepStop:
        self.path.unlink(missing_ok=True)
        self._tune_setting = os.environ.get(self._TUNE_SIGINT)
        os.environ[self._TUNE_SIGINT] = "1"
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handle)
        return self

    def _handle(self, signum: int, frame: Any) -> None:
        self.path.touch()
        signal.signal(signal.SIGINT, self._previous if self._previous is not None else signal.default_int_handler)
        # os.write, not print: a handler that prints while stderr is being written raises "reentrant call"
        os.write(2, b"\nCtrl-C: every running trial stops at its next episode boundary with a checkpoint; "
                    b"trials not started wait for --resume (Ctrl-C again to stop at once)\n")

    def __exit__(self, *exc: Any) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
        if self._tune_setting is None:
            os.environ.pop(self._TUNE_SIGINT, None)
        else:
            os.environ[self._TUNE_SIGINT] = self._tune_setting
        self.path.unlink(missing_ok=True)


def serial_order(spec: SweepSpec) -> list[Trial]:
    """The trials seed by seed: every configuration's first seed, then every configuration's second, ..."""
    return sorted(spec.trials(), key=lambda t: spec.seeds.index(int(t.values["seed"])))


def run_sweep_serial(spec: SweepSpec, out: Path) -> dict[str, Any]:
    """Every trial in this process, one after another (:func:`serial_order`), without Ray; the report is
    rewritten after each. A Ctrl-C (the running trial checkpoints at its episode boundary) stops the sweep
    with :class:`SweepInterrupted`; a trial's time limit only ends that trial's sitting."""
    out = out.resolve()
    resume = f"robo-asym sweep --resume {out} --serial"
    for t in serial_order(spec):
        print(f"sweep: trial {t.name}", file=sys.stderr)
        try:
            run_trial(t.argv, str(trial_dir(out, t)))
        except (TrialUnfinished, KeyboardInterrupt) as exc:
            # a time limit ends only this trial's sitting; a Ctrl-C (in a trial, between trials, or a second one
            # that keeps the trial's last checkpoint) ends the sweep
            if not isinstance(exc, TrialUnfinished) or exc.interrupted:
                write_report(out)
                raise SweepInterrupted(f"interrupted in trial {t.name!r}; resume with {resume}") from exc
        write_report(out)
    return _finished_or_interrupted(write_report(out), resume)


def _finished_or_interrupted(report: dict[str, Any], resume: str) -> dict[str, Any]:
    unfinished = [label for label, c in report["configs"].items() for seed, r in c["seeds"].items()
                  if not r["finished"]]
    if unfinished:
        raise SweepInterrupted(f"interrupted with {len(unfinished)} trial(s) unfinished; resume with {resume}")
    return report


class SweepInterrupted(RuntimeError):
    """The sweep stopped (Ctrl-C, a trial's time limit) before every trial finished; ``--resume`` continues it."""


# ---------------------------------------------------------------------------------------------- report
def _trial_evals(run_dir: Path) -> list[dict[str, Any]]:
    from robo_asym.train.loop import read_metrics

    if not (run_dir / "metrics.jsonl").is_file():
        return []
    return [r for r in read_metrics(run_dir) if any(k.startswith("eval/") for k in r)]


def collect(out: Path) -> dict[str, Any]:
    """Per configuration (grid values but the seed): per split, success against env steps, mean and
    95% interval across the seeds that reached that step; and each seed's last evaluation."""
    spec = load_spec(out)
    configs: dict[str, dict[str, Any]] = {}
    for t in spec.trials():
        label = " ".join(f"{k}={v}" for k, v in t.values.items() if k != "seed") or spec.preset
        c = configs.setdefault(label, {"seeds": {}, "values": {k: v for k, v in t.values.items() if k != "seed"}})
        c["seeds"][t.values["seed"]] = {"run_dir": str(trial_dir(out, t)), "evals": _trial_evals(trial_dir(out, t)),
                                        "finished": (_summary(trial_dir(out, t)) or {}).get("final", {})
                                        .get("stopped_by") == "total_steps"}
    for c in configs.values():
        splits = sorted({k.split("/")[1] for s in c["seeds"].values() for r in s["evals"] for k in r
                         if k.startswith("eval/") and k.endswith("/success_rate")})
        c["curves"] = {}
        c["final"] = {}
        for split in splits:
            key = f"eval/{split}/success_rate"
            by_step: dict[int, list[float]] = {}
            for s in c["seeds"].values():
                for r in s["evals"]:
                    if key in r:
                        by_step.setdefault(int(r["env_steps"]), []).append(float(r[key]))
            c["curves"][split] = [{"env_steps": st, "n": len(v), **dict(zip(("mean", "lo", "hi"), t_interval(v)))}
                                  for st, v in sorted(by_step.items())]
            # the final row: finished seeds only (unfinished ones are at other step counts)
            done = [s for s in c["seeds"].values() if s["finished"] and s["evals"] and key in s["evals"][-1]]
            last = [s["evals"][-1][key] for s in done]
            steps = [s["evals"][-1]["env_steps"] for s in done]
            if last:
                m, lo, hi = t_interval(last)
                c["final"][split] = {"mean": m, "lo": lo, "hi": hi, "n": len(last), "per_seed": last,
                                     "env_steps": sorted(set(steps))}
                for name in RATE_EVENTS:  # peek_push: how often each seed's actor peeked, and lost the gamble
                    rates = [s["evals"][-1].get(f"eval/{split}/{name}_rate") for s in done]
                    if all(r is not None for r in rates):
                        c["final"][split][name] = dict(zip(("mean", "lo", "hi"), t_interval(rates)), per_seed=rates)
    return {"preset": spec.preset, "spec": asdict(spec), "configs": configs, "revision": git_revision(),
            "machine": machine_info()}


def write_report(out: Path) -> dict[str, Any]:
    """``sweep.json``, ``sweep.md`` and ``sweep.png`` in ``out``, from its run directories alone."""
    report = collect(out)
    atomic_write_json(out / "sweep.json", report)
    events = [e for e in RATE_EVENTS if any(e in f for c in report["configs"].values() for f in c["final"].values())]
    lines = [f"# Sweep of {report['preset']} ({len(report['spec']['seeds'])} seeds per configuration)", "",
             "Last in-run evaluation of each finished seed: mean and 95% Student-t interval across seeds"
             + (" (peeked: the gripper was over the marker on an unflickered step that the actor acted on; decoy: the "
                 "block ended on the pad that does not count)" if events
                else "") + ".", "",
             "| configuration | split | success (95% CI) | " + "".join(f"{e} rate | " for e in events)
             + "seeds | env steps | finished |", "|---|---|---|" + "---|" * len(events) + "---|---|---|"]

    def cell(f: dict[str, Any], n: int) -> str:
        return f"{f['mean']:.2f} " + (f"[{f['lo']:.2f}, {f['hi']:.2f}]" if n > 1 else "(no interval: 1 seed)")

    for label, c in report["configs"].items():
        done = sum(s["finished"] for s in c["seeds"].values())
        if not c["final"]:  # a partial sweep: keep the configuration's row rather than drop it
            lines.append(f"| {label} | - | no final evaluation yet | {'- | ' * len(events)}0 | - | "
                         f"{done}/{len(c['seeds'])} |")
        for split, f in c["final"].items():
            rates = "".join(f"{cell(f[e], f['n']) if e in f else '-'} | " for e in events)
            lines.append(f"| {label} | {split} | {cell(f, f['n'])} | {rates}{f['n']} | "
                         f"{'/'.join(str(s) for s in f['env_steps'])} | {done}/{len(c['seeds'])} |")
    text = "\n".join(lines) + "\n"
    atomic_write_text(out / "sweep.md", text)
    _plot(report, out / "sweep.png")
    print(text)
    return report


def _plot(report: dict[str, Any], path: Path) -> None:
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    splits = sorted({s for c in report["configs"].values() for s in c["curves"]}) or ["(none)"]
    fig, axes = plt.subplots(1, len(splits), figsize=(5.5 * len(splits), 4.2), squeeze=False, sharey=True)
    for ax, split in zip(axes[0], splits):
        for label, c in report["configs"].items():
            pts = c["curves"].get(split, [])
            if not pts:
                continue
            x = [p["env_steps"] for p in pts]
            mean = [p["mean"] for p in pts]
            line, = ax.plot(x, mean, marker="o", ms=4, label=f"{label} (n={max(p['n'] for p in pts)} seeds)")
            # whiskers as well as the band, so that a curve of one evaluation still shows its interval
            err = [[m - p["lo"] for m, p in zip(mean, pts)], [p["hi"] - m for m, p in zip(mean, pts)]]
            ax.errorbar(x, mean, yerr=err, fmt="none", capsize=4, color=line.get_color(), alpha=0.8)
            ax.fill_between(x, [p["lo"] for p in pts], [p["hi"] for p in pts], alpha=0.15, color=line.get_color())
        ax.set_title(f"split: {split}")
        ax.set_xlabel("env steps")
        ax.set_xlim(left=0)
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("in-run eval success (mean, 95% t-interval over seeds)")
    handles, labels = axes[0][0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="lower center", ncol=min(3, len(labels)), frameon=False)
    fig.suptitle(f"Sweep of {report['preset']}: seeds {report['spec']['seeds']}")
    fig.tight_layout(rect=(0, 0.1, 1, 1))
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    atomic_write(path, lambda fh: fh.write(buf.getvalue()))


# ---------------------------------------------------------------------------------------------- CLI
def save_spec(out: Path, spec: SweepSpec) -> None:
    path = out / SPEC_FILE
    if path.is_file():
        if load_spec(out) != spec:
            raise ValueError(f"{out} holds another sweep ({path}); continue it with robo-asym sweep --resume {out} "
                             "(it keeps its own spec), or choose another --out")
        return
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(path, asdict(spec))


def load_spec(out: Path) -> SweepSpec:
    path = out / SPEC_FILE
    if not path.is_file():
        raise ValueError(f"{out} is not a sweep directory (no {SPEC_FILE})")
    return SweepSpec(**json.loads(path.read_text()))


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="robo-asym sweep", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", help="train preset of every trial")
    p.add_argument("--seeds", default="0,1,2", help="comma-separated run seeds (default: 0,1,2)")
    p.add_argument("--grid", action="append", default=[], metavar="FIELD=V1,V2",
                   help="a train flag and its values (repeatable; trials: every combination x every seed)")
    p.add_argument("--out", help="sweep directory (new, or the same spec again to continue it)")
    p.add_argument("--resume", metavar="DIR", help="continue the sweep in DIR after an interruption")
    p.add_argument("--report", metavar="DIR", help="only rewrite DIR's table and figure from its run directories")
    p.add_argument("--ray-address", default=None, help="join a running cluster (auto or HOST:PORT); default: a "
                   "local Ray, shut down at the end")
    p.add_argument("--cpus-per-trial", type=float, default=1.0, help="CPUs Ray reserves per trial (default: 1)")
    p.add_argument("--gpus-per-trial", type=float, default=0.0, help="GPUs Ray reserves per trial (default: 0)")
    p.add_argument("--serial", action="store_true", help="no Ray: the trials one after another in this process, "
                   "seed by seed; Ctrl-C checkpoints the running trial (also with --resume)")
    return p


def sweep_main(argv: Sequence[str]) -> int:
    argv = list(argv)
    train_args = argv[argv.index("--") + 1:] if "--" in argv else []
    own = argv[:argv.index("--")] if "--" in argv else argv
    out: Path | None = None
    try:
        args = build_parser().parse_args(own)
        if args.report:
            write_report(Path(args.report))
            return 0
        from robo_asym.distributed.session import check_address, require_ray

        check_address(args.ray_address)
        if args.serial and args.ray_address:
            raise ValueError("--serial runs without Ray; do not pass --ray-address with it")
        if args.resume:
            given = [f for f, v in (("--preset", args.preset), ("--out", args.out), ("--grid", args.grid),
                                    ("-- train args", train_args)) if v]
            if given or args.seeds != "0,1,2":
                raise ValueError(f"--resume continues the sweep with its saved spec; do not pass {given or '--seeds'}")
            out, resume = Path(args.resume), True
            spec = load_spec(out)
        else:
            if not args.preset or not args.out:
                raise ValueError("--preset and --out are required (or --resume DIR / --report DIR)")
            spec = SweepSpec(preset=args.preset, seeds=parse_seeds(args.seeds),
                             grid=absolute_grid(parse_grid(args.grid)),
                             train_args=absolute_paths(train_args), cpus_per_trial=args.cpus_per_trial,
                             gpus_per_trial=args.gpus_per_trial)
            out, resume = Path(args.out), (Path(args.out) / SPEC_FILE).is_file()
        validate(spec)
        if not args.serial:
            require_ray()
        save_spec(out, spec)
        print(f"sweep: {len(spec.trials())} trials of {spec.preset} in {out}", file=sys.stderr)
        if args.serial:
            run_sweep_serial(spec, out)
        else:
            run_sweep(spec, out, address=args.ray_address, resume=resume)
    except SweepInterrupted as exc:
        print(f"robo-asym sweep: {exc}", file=sys.stderr)
        return 130
    except KeyboardInterrupt:  # a second Ctrl-C (Ray sweep) or one before the trials: the last checkpoints stay
        print("robo-asym sweep: stopped at once" + (f"; resume with robo-asym sweep --resume {out}" if out else ""),
              file=sys.stderr)
        return 130
    except (ValueError, ImportError, RuntimeError, ConnectionError) as exc:
        print(f"robo-asym sweep: error: {exc}", file=sys.stderr)
        return 2
    return 0
