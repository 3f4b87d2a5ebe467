"""Evaluation reports: eval.json, eval.md (Markdown table) and bar/sweep charts (matplotlib, Agg)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from robo_asym.io import atomic_write, atomic_write_text


def markdown_table(runs: Mapping[str, Mapping[str, Mapping[str, Any]]]) -> str:
    """runs: name -> split -> result."""
    splits = sorted({s for r in runs.values() for s in r}, key=lambda s: (s != "none", s != "train", s))
    head = "| run | " + " | ".join(f"{s} success (95% CI)" for s in splits) + " | " + " | ".join(
        f"{s} final dist (m)" for s in splits) + " |"
    sep = "|" + "---|" * (1 + 2 * len(splits))
    rows = [head, sep]
    for name, res in runs.items():
        cells = []
        for s in splits:
            r = res.get(s)
            cells.append("-" if r is None else f"{r['success_rate']:.2f} [{r['ci95'][0]:.2f}, {r['ci95'][1]:.2f}] "
                         f"(n={r['episodes']})")
        for s in splits:
            r = res.get(s)
            cells.append("-" if r is None else f"{r['mean_final_distance']:.3f}")
        rows.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(rows) + "\n"


def _save_fig(fig, path: Path) -> None:
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    atomic_write(path, lambda f: f.write(buf.getvalue()))


def bar_chart(runs: Mapping[str, Mapping[str, Mapping[str, Any]]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    splits = sorted({s for r in runs.values() for s in r}, key=lambda s: (s != "none", s != "train", s))
    fig, ax = plt.subplots(figsize=(1.8 + 1.6 * len(splits) * max(1, len(runs)) / 2, 3.2))
    width = 0.8 / max(1, len(runs))
    x = np.arange(len(splits))
    for i, (name, res) in enumerate(runs.items()):
        vals = [res[s]["success_rate"] if s in res else np.nan for s in splits]
        lo = [max(0.0, res[s]["success_rate"] - res[s]["ci95"][0]) if s in res else 0 for s in splits]
        hi = [max(0.0, res[s]["ci95"][1] - res[s]["success_rate"]) if s in res else 0 for s in splits]
        ax.bar(x + (i - (len(runs) - 1) / 2) * width, vals, width, yerr=[lo, hi], capsize=3, label=name)
    ax.set_xticks(x, splits)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success rate (95% Wilson CI)")
    ax.legend(fontsize=7, loc="lower left")
    _save_fig(fig, path)
    plt.close(fig)


def sweep_chart(factor: str, curves: Mapping[str, list[tuple[float, Mapping[str, Any]]]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(4.5, 3.2))
    for name, pts in curves.items():
        xs = [p[0] for p in pts]
        ys = [p[1]["success_rate"] for p in pts]
        ax.plot(xs, ys, marker="o", label=name)
        ax.fill_between(xs, [p[1]["ci95"][0] for p in pts], [p[1]["ci95"][1] for p in pts], alpha=0.2)
    ax.set_xlabel(f"{factor} strength (1 = train range)")
    ax.set_ylabel("success rate")
    ax.set_ylim(0, 1.05)
    ax.axvline(1.0, color="grey", lw=0.8, ls="--")
    ax.legend(fontsize=7)
    _save_fig(fig, path)
    plt.close(fig)


def write_markdown(path: Path, text: str) -> None:
    atomic_write_text(path, text)
