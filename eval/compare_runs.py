"""Side-by-side learning curves of several runs (e.g. the state critic against the history critic).

    .venv/bin/python eval/compare_runs.py runs/bench/pp-state-nofilter-s1 runs/bench/pp-history-s1 \
        --json eval/results/compare_push_critics.json [--png eval/results/compare_push_critics.png]

Reads each RUN_DIR/metrics.jsonl (so a run that is still going, or stopped between sittings, can
be compared at the steps it has reached) and, where present, RUN_DIR/benchmark.json's final
evaluation. A run may also be the JSON that learning_benchmark.py wrote (eval/results/*.json): its
curve stays comparable after the run directory is gone. Prints the in-run evaluation success per
split at every env-step count any run evaluated, and writes the same as JSON (and a PNG). Not a test.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from robo_asym.evaluation.report import curve_chart, run_label, task_label
from robo_asym.io import atomic_write_json, git_revision, machine_info
from robo_asym.train.loop import read_metrics


def run_summary(run_dir: Path) -> dict[str, Any]:
    """Config kinds, in-run evaluations and (if any) the benchmark's final evaluation of one run:
    a run directory, or the JSON that ``learning_benchmark.py`` wrote for it (``eval/results/``),
    which outlives the run directory."""
    return load_run(run_dir)[0]


def load_run(run_dir: Path) -> tuple[dict[str, Any], dict[str, Any], str | None]:
    """``run_summary``'s summary, the run's config (``TrainConfig.to_dict()``) and its preset where known."""
    if run_dir.is_file():
        try:
            report = json.loads(run_dir.read_text())
        except (OSError, ValueError) as exc:
            raise ValueError(f"{run_dir} is not readable JSON: {exc}") from exc
        if not isinstance(report, dict) or report.get("benchmark") != "learning" or "curve" not in report:
            raise ValueError(f"{run_dir} is not a learning_benchmark.py result (no 'benchmark': 'learning' curve)")
        summary = _summary(run_dir, report["config"], report["curve"], _final_evals(report), report.get("env_steps"),
                           report.get("updates"))
        return summary, report["config"], report.get("preset")
    cfg_path = run_dir / "config.json"
    if not cfg_path.is_file():
        raise ValueError(f"{run_dir} is not a run directory (no config.json) nor a benchmark JSON")
    cfg = json.loads(cfg_path.read_text())
    cfg = cfg.get("config", cfg)
    rows = read_metrics(run_dir)
    bench = run_dir / "benchmark.json"
    final, preset = None, None
    if bench.is_file():
        report = json.loads(bench.read_text())
        final, preset = _final_evals(report), report.get("preset")
    last = rows[-1] if rows else {}
    return _summary(run_dir, cfg, rows, final, last.get("env_steps", 0), last.get("updates", 0)), cfg, preset


def _final_evals(report: dict[str, Any]) -> dict[str, Any]:
    """A benchmark report's final evaluation per actor weights (reports written before
    final_eval_by_weights evaluated the online actor only)."""
    return report.get("final_eval_by_weights") or {"online": report["final_eval"]}


def _summary(run: Path, cfg: dict[str, Any], rows: list[dict[str, Any]], final: dict[str, Any] | None,
             env_steps: int | None, updates: int | None) -> dict[str, Any]:
    evals: dict[str, dict[int, float]] = {}
    for r in rows:
        for k, v in r.items():
            if k.startswith("eval/") and k.endswith("/success_rate"):
                evals.setdefault(k.split("/")[1], {})[int(r["env_steps"])] = v
    agent = cfg.get("agent", {})
    return {"run": str(run), "critic": agent.get("critic"), "actor": agent.get("actor"), "seed": cfg.get("seed"),
            "env_steps": env_steps or 0, "updates": updates or 0, "evals": evals, "final_eval_by_weights": final}


def run_labels(configs: list[dict[str, Any]], runs: list[str], presets: list[str | None] | None = None) -> list[str]:
    """A legend label per run from its config (critic, recipe, seed; the actor too where the runs' actors
    differ; the preset, or else the task, first where those differ: the title names them when all share
    one). Runs whose labels would be the same get their file or directory name added."""
    actors = {(c.get("agent") or {}).get("actor") for c in configs}
    tasks = [task_label(c, p) for c, p in zip(configs, presets or [None] * len(configs))]
    labels = [run_label(c, actor=len(actors) > 1) for c in configs]
    if len(set(tasks)) > 1:
        labels = [f"{t}: {lab}" for t, lab in zip(tasks, labels)]
    return [f"{lab} [{Path(r).stem}]" if labels.count(lab) > 1 else lab for lab, r in zip(labels, runs)]


def comparison_lines(loaded: list[tuple[dict[str, Any], dict[str, Any], str | None]]) -> list[dict[str, Any]]:
    """``curve_chart`` lines: one colour per run, one line style per split; split-major, so that a
    two-column legend has a column per split."""
    labels = run_labels([c for _, c, _ in loaded], [s["run"] for s, _, _ in loaded], [p for _, _, p in loaded])
    splits = sorted({sp for s, _, _ in loaded for sp in s["evals"]}, key=lambda sp: (sp != "train", sp))
    return [{"label": f"{lab}, {split}", "points": list(s["evals"][split].items()),
             "episodes": cfg.get("eval_episodes"), "color": f"C{i % 10}", "style": ("-", "--", ":", "-.")[j % 4],
             "marker": ("o", "s", "^", "v")[j % 4]}
            for j, split in enumerate(splits) for i, ((s, cfg, _), lab) in enumerate(zip(loaded, labels))
            if split in s["evals"]]


def comparison_title(loaded: list[tuple[dict[str, Any], dict[str, Any], str | None]]) -> str:
    tasks = sorted({task_label(cfg, preset) for _, cfg, preset in loaded})
    actors = sorted({(cfg.get("agent") or {}).get("actor", "?") for _, cfg, _ in loaded})
    episodes = sorted({str(cfg.get("eval_episodes", "?")) for _, cfg, _ in loaded})
    actor = f", {actors[0]} actor" if len(actors) == 1 else ""
    return (f"{' / '.join(tasks)}{actor}: in-run evaluation success rate per run and split\n"
            f"shaded: 95% Wilson interval ({' / '.join(episodes)} episodes per evaluation)")


def plot_comparison(loaded: list[tuple[dict[str, Any], dict[str, Any], str | None]], png: Path) -> dict[str, Any]:
    """The runs' in-run evaluation curves in one chart (``load_run``'s triples); returns its texts."""
    splits = {sp for s, _, _ in loaded for sp in s["evals"]}
    return curve_chart(comparison_lines(loaded), png, comparison_title(loaded), legend_cols=min(len(splits), 3))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+", help="run directories or learning_benchmark.py JSON files")
    p.add_argument("--json", required=True, help="where to write the comparison")
    p.add_argument("--png", default=None, help="curve plot (default: the --json path with .png)")
    args = p.parse_args()
    loaded = [load_run(Path(r)) for r in args.runs]  # every run is checked before anything is written
    summaries = [s for s, _, _ in loaded]
    names = [f"{Path(s['run']).name} ({s['critic']})" for s in summaries]
    splits = sorted({sp for s in summaries for sp in s["evals"]})
    steps = sorted({st for s in summaries for sp in s["evals"].values() for st in sp})
    for split in splits:
        print(f"\nin-run evaluation on {split} (success rate)")
        print(f"{'env steps':>10} " + " ".join(f"{n:>34}" for n in names))
        for st in steps:
            vals = [s["evals"].get(split, {}).get(st) for s in summaries]
            print(f"{st:>10} " + " ".join(f"{'-' if v is None else f'{v:.2f}':>34}" for v in vals))
    for n, s in zip(names, summaries):
        print(f"{n}: {s['env_steps']} env steps, {s['updates']} updates so far")
        for w, res in (s["final_eval_by_weights"] or {}).items():
            print(f"  final ({w} actor): " + ", ".join(
                f"{sp} {r['success_rate']:.2f} [{r['ci95'][0]:.2f}, {r['ci95'][1]:.2f}] (n={r['episodes']})"
                for sp, r in res.items()))
    atomic_write_json(args.json, {"benchmark": "compare_runs", "runs": summaries, "revision": git_revision(),
                                  "machine": machine_info()})
    png = Path(args.png) if args.png else Path(args.json).with_suffix(".png")
    plot_comparison(loaded, png)
    print(f"wrote {args.json}, {png}")


if __name__ == "__main__":
    main()
