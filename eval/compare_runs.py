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
import io
import json
from pathlib import Path
from typing import Any

from robo_asym.io import atomic_write, atomic_write_json, git_revision, machine_info
from robo_asym.train.loop import read_metrics


def run_summary(run_dir: Path) -> dict[str, Any]:
    """Config kinds, in-run evaluations and (if any) the benchmark's final evaluation of one run:
    a run directory, or the JSON that ``learning_benchmark.py`` wrote for it (``eval/results/``),
    which outlives the run directory."""
    if run_dir.is_file():
        try:
            report = json.loads(run_dir.read_text())
        except (OSError, ValueError) as exc:
            raise ValueError(f"{run_dir} is not readable JSON: {exc}") from exc
        if not isinstance(report, dict) or report.get("benchmark") != "learning" or "curve" not in report:
            raise ValueError(f"{run_dir} is not a learning_benchmark.py result (no 'benchmark': 'learning' curve)")
        return _summary(run_dir, report["config"], report["curve"], _final_evals(report), report.get("env_steps"),
                        report.get("updates"))
    cfg_path = run_dir / "config.json"
    if not cfg_path.is_file():
        raise ValueError(f"{run_dir} is not a run directory (no config.json) nor a benchmark JSON")
    cfg = json.loads(cfg_path.read_text())
    cfg = cfg.get("config", cfg)
    rows = read_metrics(run_dir)
    bench = run_dir / "benchmark.json"
    final = None
    if bench.is_file():
        final = _final_evals(json.loads(bench.read_text()))
    last = rows[-1] if rows else {}
    return _summary(run_dir, cfg, rows, final, last.get("env_steps", 0), last.get("updates", 0))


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


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+", help="run directories or learning_benchmark.py JSON files")
    p.add_argument("--json", required=True, help="where to write the comparison")
    p.add_argument("--png", default=None, help="curve plot (default: the --json path with .png)")
    args = p.parse_args()
    summaries = [run_summary(Path(r)) for r in args.runs]  # every run is checked before anything is written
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
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    styles = ("-", "--", ":", "-.")
    for i, (n, s) in enumerate(zip(names, summaries)):
        for j, split in enumerate(splits):
            style = styles[j % len(styles)]
            pts = sorted(s["evals"].get(split, {}).items())
            ax.plot([a for a, _ in pts], [b for _, b in pts], style, marker="o", ms=3, color=f"C{i}",
                    label=f"{n} {split}")
    ax.set_xlabel("env steps")
    ax.set_ylabel("success rate (in-run evaluation)")
    ax.set_ylim(0, 1.05)
    ax.legend(fontsize=6)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    atomic_write(png, lambda f: f.write(buf.getvalue()))
    print(f"wrote {args.json}, {png}")


if __name__ == "__main__":
    main()
