"""Two routes to an image policy side by side (asymmetric actor-critic against DAgger distillation), from
the model cards that eval/ship_policy.py writes (each card's numbers are its exported file's own eval).

    .venv/bin/python eval/compare_routes.py \\
        --route "asymmetric AC, state critic=assets/policies/push-pixels.json" \\
        --route "DAgger from the scripted expert=assets/policies/push-student.json" \\
        --json eval/results/routes_push.json --png eval/results/routes_push.png

Prints one table (per route: seed, env steps, learner updates, wall time, success with its 95% Wilson
interval per split) and writes it as JSON and as a bar chart. Routes are only comparable on the same
splits and evaluation seeds: a card evaluated on other episodes is refused. Not a test.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any


def parse_route(text: str) -> tuple[str, Path]:
    label, sep, path = text.rpartition("=")
    if not sep or not label.strip() or not path.strip():
        raise argparse.ArgumentTypeError(f"--route must be LABEL=CARD.json, got {text!r}")
    return label.strip(), Path(path.strip())


def load_card(path: Path) -> dict[str, Any]:
    try:
        card = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise SystemExit(f"{path}: not a readable model card ({exc})") from exc
    missing = [k for k in ("results", "env_steps", "updates", "episodes", "eval_seed") if k not in card]
    if missing:
        raise SystemExit(f"{path}: not a model card from eval/ship_policy.py (missing {missing})")
    return card


def compare(routes: list[tuple[str, Path]]) -> dict[str, Any]:
    cards = {label: load_card(path) for label, path in routes}
    episodes = {(c["episodes"], c["eval_seed"]) for c in cards.values()}
    if len(episodes) > 1:
        raise SystemExit(f"the cards were evaluated on different episodes (episodes, seed): {sorted(episodes)}; "
                         "ship them again with the same --episodes and --seed")
    splits = [s for s in next(iter(cards.values()))["results"] if all(s in c["results"] for c in cards.values())]
    rows = {}
    for label, card in cards.items():
        rows[label] = {
            "card": str(dict(routes)[label]), "route": card.get("route", "asymmetric actor-critic"),
            "seed": card.get("seed"), "env_steps": card["env_steps"], "updates": card["updates"],
            "train_wall_s": card.get("train_wall_s"), "splits": {s: card["results"][s] for s in splits},
        }
    return {"episodes": episodes.pop(), "splits": splits, "routes": rows}


def markdown(report: dict[str, Any]) -> str:
    splits = report["splits"]
    head = "| route | seed | env steps | updates | wall time (h) | " + " | ".join(splits) + " |"
    lines = [head, "|" + "---|" * (5 + len(splits))]
    for label, r in report["routes"].items():
        wall = f"{r['train_wall_s'] / 3600:.2f}" if r["train_wall_s"] else "not recorded"
        cells = [f"{r['splits'][s]['success_rate']:.2f} [{r['splits'][s]['ci95'][0]:.2f}, "
                 f"{r['splits'][s]['ci95'][1]:.2f}]" for s in splits]
        lines.append(f"| {label} | {r['seed']} | {r['env_steps']:,} | {r['updates']:,} | {wall} | "
                     + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--route", action="append", type=parse_route, required=True, metavar="LABEL=CARD.json")
    p.add_argument("--json", default=None)
    p.add_argument("--png", default=None)
    args = p.parse_args(argv)
    if len(args.route) < 2:
        p.error("give at least two --route entries to compare")
    report = compare(args.route)
    n, seed = report["episodes"]
    print(f"{n} episodes per split, env seeds {seed}..{seed + n - 1}\n")
    print(markdown(report))
    from robo_asym.io import atomic_write_json, git_revision, machine_info

    if args.json:
        atomic_write_json(args.json, {**report, "revision": git_revision(), "machine": machine_info()})
        print(f"wrote {args.json}")
    if args.png:
        from robo_asym.evaluation.report import bar_chart

        bar_chart({label: r["splits"] for label, r in report["routes"].items()}, Path(args.png),
                  title=f"Routes to an image policy ({n} episodes per split, seeds {seed}..{seed + n - 1})")
        print(f"wrote {args.png}")
    return report


if __name__ == "__main__":
    main()
