"""Evaluation reports: eval.json, eval.md (Markdown table) and charts (matplotlib, Agg): per-split bars, sweep
curves and learning curves (``eval/learning_benchmark.py``, ``eval/compare_runs.py``), each with 95% Wilson
intervals and labels made from the runs' configs."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from robo_asym.io import atomic_write, atomic_write_text


def _split_key(s: str) -> tuple[bool, bool, str]:
    return (s != "none", s != "train", s)


def markdown_table(runs: Mapping[str, Mapping[str, Mapping[str, Any]]]) -> str:
    """runs: name -> split -> result."""
    splits = sorted({s for r in runs.values() for s in r}, key=_split_key)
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


def seeds_table(groups: Mapping[str, Mapping[str, Any]]) -> str:
    """The Markdown table of :func:`robo_asym.evaluation.core.across_seeds`'s groups."""
    from robo_asym.evaluation.core import events_line

    rows = ["| configuration | split | success: mean over seeds (95% t CI) | seeds | per seed | "
            "all episodes pooled (95% Wilson) | events (pooled) |", "|---|---|---|---|---|---|---|"]
    for label, g in groups.items():
        for split, r in sorted(g["splits"].items(), key=lambda kv: _split_key(kv[0])):
            p = r["pooled"]
            rows.append(f"| {label} | {split} | {r['success_rate']:.2f} [{r['ci95'][0]:.2f}, {r['ci95'][1]:.2f}] | "
                        f"{r['n_seeds']} | {' / '.join(f'{v:.2f}' for v in r['per_seed'])} | "
                        f"{p['successes']}/{p['episodes']} [{p['ci95'][0]:.2f}, {p['ci95'][1]:.2f}] | "
                        f"{events_line(r) or '-'} |")
    return "\n".join(rows) + "\n"


# ---------------------------------------------------------------------------------------------- labels
def recipe_label(cfg: Mapping[str, Any]) -> str:
    """The training recipe of a run's config (``TrainConfig.to_dict()``), in the words of the benchmark
    names: ``"demos100 bc8"``, ``"demos100 bc8 nofilter"`` (no Q-filter on the BC term), ``"no demos"``."""
    agent = cfg.get("agent") or {}
    parts = [f"demos{cfg['demo_episodes']}"] if cfg.get("demo_episodes") else []
    if agent.get("bc_weight"):
        parts.append(f"bc{agent['bc_weight']:g}")
        if not agent.get("bc_q_filter", True):
            parts.append("nofilter")
    if agent.get("encoder_precision") == "bfloat16":
        parts.append("bf16")
    if agent.get("random_conv"):
        parts.append(f"rconv{agent['random_conv']:g}")
    if agent.get("encoder_head") == "spatial-softmax":
        parts.append("ssm")
    if agent.get("augment", True):
        parts += _view_augment_words(agent)
    for key, words in (("init_actor", "from "), ("init_encoder", "encoder from ")):
        if cfg.get(key):
            parts.append(words + Path(str(cfg[key])).name)
    if cfg.get("critic_warmup_updates"):
        parts.append(f"critic warm-up {cfg['critic_warmup_updates']}")
    if agent.get("freeze_encoder"):
        parts.append("encoder frozen")
    return " ".join(parts) or "no demos"


def _view_augment_words(agent: Mapping[str, Any]) -> list[str]:
    """``rot5 zoom0.08 tilt6 jitter0.4 pad8``: the image augmentations that differ from the defaults."""
    words = [f"{tag}{agent[key]:g}" for key, tag in (("aug_rotate_deg", "rot"), ("aug_zoom", "zoom"),
                                                       ("aug_tilt_deg", "tilt"), ("aug_colour_jitter", "jitter"))
             if agent.get(key)]
    return words + ([f"pad{agent['aug_pad']}"] if agent.get("aug_pad", 4) != 4 else [])


def run_label(cfg: Mapping[str, Any], actor: bool = False) -> str:
    """A run's legend label from its config: ``"state critic, demos100 bc8, seed 1"`` (with
    ``"recurrent actor, "`` after the critic when ``actor``)."""
    agent = cfg.get("agent") or {}
    parts = [f"{agent.get('critic', '?')} critic"]
    if actor:
        parts.append(f"{agent.get('actor', '?')} actor")
    parts.append(recipe_label(cfg))
    if cfg.get("seed") is not None:
        parts.append(f"seed {cfg['seed']}")
    return ", ".join(parts)


def task_label(cfg: Mapping[str, Any], preset: str | None = None) -> str:
    """The preset's name where known, else the config's task (flat configs, or the nested ``env``)."""
    return preset or (cfg.get("env") or {}).get("task") or cfg.get("task") or "?"


def wilson_band(rates: Sequence[float], episodes: int) -> tuple[list[float], list[float]]:
    """95% Wilson interval around each success rate measured on ``episodes`` episodes."""
    from robo_asym.evaluation.core import wilson_interval

    bounds = [wilson_interval(round(r * episodes), episodes) for r in rates]
    return [lo for lo, _ in bounds], [hi for _, hi in bounds]


def _episodes_text(counts: set) -> str:
    return f"{counts.pop()} episodes" if len(counts) == 1 else "each run's eval_episodes"


# ---------------------------------------------------------------------------------------------- charts
#: The gid of the line drawn along the axis for a zero-height bar (``bar_chart``'s texts count them).
ZERO_MARKER = "zero-bar"
SUCCESS_AXIS = "success rate (fraction of episodes)"


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save_fig(fig, path: Path) -> None:
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    atomic_write(path, lambda f: f.write(buf.getvalue()))


def _texts(ax, legend) -> dict[str, Any]:
    """What a reader sees of a chart, for callers and tests (``bands``: the shaded intervals drawn)."""
    from matplotlib.collections import PolyCollection

    return {"title": ax.get_title(), "xlabel": ax.get_xlabel(), "ylabel": ax.get_ylabel(),
            "xticklabels": [t.get_text() for t in ax.get_xticklabels()], "values": [t.get_text() for t in ax.texts],
            "bands": sum(isinstance(c, PolyCollection) for c in ax.collections),
            "zero_markers": sum(c.get_gid() == ZERO_MARKER for c in ax.collections),
            "legend": [t.get_text() for t in legend.get_texts()] if legend else []}


def _legend_below(ax, ncol: int, offset: float = 0.16):
    """A legend under the axes (never over the data)."""
    return ax.legend(loc="upper center", bbox_to_anchor=(0.5, -offset), ncol=max(1, ncol), fontsize=7,
                     frameon=False, columnspacing=1.5)


def _bar_value(ax, x: float, value: float, colour: str, width: float) -> None:
    """The bar's value as text above its top (inside it near 1). A zero-height bar also gets a thick line
    in its colour along the axis, so that it reads as a bar of height 0 and not as a missing one."""
    if value == 0:
        ax.hlines(0.0, x - width / 2, x + width / 2, colors=colour, lw=4, zorder=4, clip_on=False, gid=ZERO_MARKER)
    inside = value > 0.9
    ax.text(x, value - 0.02 if inside else value + 0.02, f"{value:.2f}", ha="center", va="top" if inside else "bottom",
            fontsize=7, zorder=5, bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": colour, "lw": 0.8,
                                        "alpha": 0.9})


def _end_labels(ax, ends: Sequence[tuple[float, float, str]], min_gap: float = 0.05) -> None:
    """Each line's last value as text right of its last point, in the line's colour; labels at the same x
    closer than ``min_gap`` (y-axis units) are pushed apart so none hides another."""
    if ends:  # room for the labels inside the axes
        lo, hi = ax.get_xlim()
        ax.set_xlim(lo, hi + 0.09 * (hi - lo))
    placed: dict[float, float] = {}  # x -> the highest label there so far
    for x, y, colour in sorted(ends, key=lambda e: (e[0], e[1])):
        ty = max(y, placed[x] + min_gap) if x in placed else y
        placed[x] = ty
        ax.annotate(f"{y:.2f}", (x, y), xytext=(6, (ty - y) * _points_per_unit(ax)), textcoords="offset points",
                    ha="left", va="center", fontsize=7, color=colour, annotation_clip=False)


def _points_per_unit(ax) -> float:
    """Typographic points per y-axis data unit (for offsets in points)."""
    lo, hi = ax.get_ylim()
    return ax.bbox.height * 72 / ax.figure.dpi / (hi - lo)


def _default_bar_title(runs: Mapping[str, Mapping[str, Mapping[str, Any]]]) -> str:
    episodes = {r.get("episodes") for res in runs.values() for r in res.values()}
    seeds = {r.get("seed") for res in runs.values() for r in res.values()}
    parts = [_episodes_text(episodes) + " per split"] if None not in episodes else []
    if len(seeds) == 1 and None not in seeds:
        parts.append(f"seed {seeds.pop()}")
    return "Evaluation: success rate per split" + (f" ({', '.join(parts)})" if parts else "")


def bar_chart(runs: Mapping[str, Mapping[str, Mapping[str, Any]]], path: Path,
              title: str | None = None, interval: str = "95% Wilson interval") -> dict[str, Any]:
    """Success per split (x) and run (one colour each), its value written on each bar and ``ci95`` as
    error bars (``interval`` says which interval that is). ``title``: what was evaluated (default: from the
    results' episodes and seed). Returns the chart's texts (title, axis labels, split ticks, legend)."""
    plt = _pyplot()
    import numpy as np

    splits = sorted({s for r in runs.values() for s in r}, key=_split_key)
    fig, ax = plt.subplots(figsize=(2.4 + 1.6 * len(splits) * max(1, len(runs)) / 2, 3.4))
    width = 0.8 / max(1, len(runs))
    x = np.arange(len(splits))
    for i, (name, res) in enumerate(runs.items()):
        colour, xs = f"C{i % 10}", x + (i - (len(runs) - 1) / 2) * width
        vals = [res[s]["success_rate"] if s in res else np.nan for s in splits]
        lo = [max(0.0, res[s]["success_rate"] - res[s]["ci95"][0]) if s in res else 0 for s in splits]
        hi = [max(0.0, res[s]["ci95"][1] - res[s]["success_rate"]) if s in res else 0 for s in splits]
        ax.bar(xs, vals, width * 0.92, yerr=[lo, hi], capsize=3, color=colour, label=name,
               error_kw={"elinewidth": 1, "ecolor": "black"})
        for xi, v in zip(xs, vals):
            if not math.isnan(v):
                _bar_value(ax, xi, v, colour, width * 0.92)
    ax.set_xticks(x, splits)
    ax.set_xlabel("randomisation split")
    ax.set_ylim(0, 1.05)
    ax.set_ylabel(SUCCESS_AXIS)
    ax.set_title((title or _default_bar_title(runs)) + f"\nerror bars: {interval}", fontsize=9)
    legend = _legend_below(ax, min(len(runs), 3), offset=0.2)
    texts = _texts(ax, legend)
    _save_fig(fig, path)
    plt.close(fig)
    return texts


def sweep_chart(factor: str, curves: Mapping[str, list[tuple[float, Mapping[str, Any]]]], path: Path,
                title: str | None = None) -> dict[str, Any]:
    """Success against the strength of ``factor`` per run, 95% Wilson intervals shaded. Returns the texts."""
    plt = _pyplot()

    fig, ax = plt.subplots(figsize=(5, 3.4))
    ax.set_ylim(0, 1.05)
    ends = []
    for i, (name, pts) in enumerate(curves.items()):
        xs = [p[0] for p in pts]
        ys = [p[1]["success_rate"] for p in pts]
        ax.plot(xs, ys, marker="o", ms=4, color=f"C{i % 10}", label=name, clip_on=False, zorder=3)
        ax.fill_between(xs, [p[1]["ci95"][0] for p in pts], [p[1]["ci95"][1] for p in pts], color=f"C{i % 10}",
                        alpha=0.15, lw=0)
        if pts:
            ends.append((xs[-1], ys[-1], f"C{i % 10}"))
    _end_labels(ax, ends)
    episodes = {p[1].get("episodes") for pts in curves.values() for p in pts}
    n = f" ({_episodes_text(episodes)} per point)" if None not in episodes else ""
    ax.set_title((title or f"Success rate against {factor} strength{n}") + "\nshaded: 95% Wilson interval",
                 fontsize=9)
    ax.set_xlabel(f"{factor} strength (× the train range; dashed line: 1 = train)")
    ax.set_ylabel(SUCCESS_AXIS)
    ax.axvline(1.0, color="grey", lw=0.8, ls="--")
    legend = _legend_below(ax, min(len(curves), 3))
    texts = _texts(ax, legend)
    _save_fig(fig, path)
    plt.close(fig)
    return texts


def curve_chart(lines: Sequence[Mapping[str, Any]], path: Path, title: str, legend_cols: int = 1) -> dict[str, Any]:
    """Learning curves: success rate against env steps (shown in thousands). Each line: ``label``,
    ``points`` [(env_steps, success_rate)], optional ``episodes`` (the evaluation size: a shaded 95% Wilson
    band around the points), ``color``, ``style``, ``marker`` (None: no markers), ``alpha``. The legend goes
    under the axes. Returns the chart's texts."""
    plt = _pyplot()

    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    ax.set_ylim(0, 1.05)
    ends = []
    for i, line in enumerate(lines):
        pts = sorted((s, r) for s, r in line["points"] if r is not None and not math.isnan(r))
        xs, ys = [s / 1000 for s, _ in pts], [r for _, r in pts]
        colour = line.get("color") or f"C{i % 10}"
        ax.plot(xs, ys, ls=line.get("style", "-"), marker=line.get("marker", "o"), ms=3.5, lw=1.4, color=colour,
                alpha=line.get("alpha", 1.0), label=line["label"], clip_on=False, zorder=3)
        if line.get("episodes") and pts:
            lo, hi = wilson_band(ys, line["episodes"])
            ax.fill_between(xs, lo, hi, color=colour, alpha=0.13, lw=0)
            ends.append((xs[-1], ys[-1], colour))  # the evaluated lines' last values (not the rollout averages)
    ax.set_xlim(left=0)  # before the end labels, which widen the axes from it
    _end_labels(ax, ends)
    return _finish_line_chart(fig, ax, path, title, "env steps (thousands)", SUCCESS_AXIS, legend_cols)


def _finish_line_chart(fig, ax, path: Path, title: str, xlabel: str, ylabel: str, legend_cols: int) -> dict[str, Any]:
    """The common end of the line charts: x from 0, labels, a light grid, the title, the legend below the axes;
    saves and closes the figure and returns its texts."""
    ax.set_xlim(left=0)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3, lw=0.5)
    ax.set_title(title, fontsize=9)
    legend = _legend_below(ax, legend_cols)
    texts = _texts(ax, legend)
    _save_fig(fig, path)
    _pyplot().close(fig)
    return texts


def mean_band_chart(lines: Sequence[Mapping[str, Any]], path: Path, title: str, xlabel: str, ylabel: str,
                    reference: tuple[float, str] | None = None) -> dict[str, Any]:
    """Curves of a mean across seeds with its interval shaded. Each line: ``label``, ``points``
    [(x, mean, lo, hi)] and optional ``style`` (a dashed line stays visible on top of a solid one it
    matches); ``reference`` (value, label) draws a dashed grey horizontal line. Returns the texts."""
    plt = _pyplot()

    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    for i, line in enumerate(lines):
        xs, mean, lo, hi = (list(v) for v in zip(*line["points"])) if line["points"] else ([], [], [], [])
        colour = f"C{i % 10}"
        ax.plot(xs, mean, lw=1.4, ls=line.get("style", "-"), color=colour, label=line["label"], zorder=3 + i)
        ax.fill_between(xs, lo, hi, color=colour, alpha=0.15, lw=0)
    if reference is not None:
        ax.axhline(reference[0], color="grey", lw=0.9, ls="--", label=reference[1])
    return _finish_line_chart(fig, ax, path, title, xlabel, ylabel, 2)


def write_markdown(path: Path, text: str) -> None:
    atomic_write_text(path, text)
