"""``robo-asym eval``: success per randomisation split (with 95% Wilson intervals), transfer sweeps,
attribution of a transfer gap to randomisation groups, several runs side by side, the scripted
expert as a reference row, rerun recordings.

``--attribute heldout`` answers "which of heldout's changes breaks the policy?": for every group
(texture, colour, lighting, camera, ...) that heldout randomises differently from the run's training
split, it evaluates the training split with only that group taken from heldout.

``--weights online,target`` evaluates each run with its trained actor and with the Polyak-averaged
target actor side by side (default: the weights the run names in ``eval_weights``).

Every input is checked before any checkpoint is loaded or episode run; outputs are written atomically.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import multiprocessing as mp
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

from robo_asym.io import atomic_write_json, git_revision


class _Target(NamedTuple):
    """A checkpoint to evaluate and the actor weights to act with."""

    path: str
    weights: str


#: sweep factor -> randomisation groups scaled by the level (others stay as in ``train``).
SWEEP_FACTORS: dict[str, tuple[str, ...]] = {
    "camera": ("camera",),
    "lighting": ("lighting",),
    "texture": ("texture", "colour"),
    "dynamics": ("dynamics",),
    "noise": ("noise",),
    "strength": (),  # every group: the global strength
}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="robo-asym eval", description=__doc__)
    p.add_argument("targets", nargs="*", help="run directories or checkpoint files (several: side by side)")
    p.add_argument("--expert", default=None, help="also evaluate the scripted expert of this task (reference row)")
    p.add_argument("--splits", default="none,train,heldout", help="comma-separated randomisation splits")
    p.add_argument("--episodes", type=int, default=50, help="episodes per split (and per sweep level)")
    p.add_argument("--seed", type=int, default=0, help="episode i uses env seed seed+i (same layouts on every split)")
    p.add_argument("--out", required=True, help="output folder: eval.json, eval.md, eval.png, sweep_*.png/json")
    p.add_argument("--rerun", default=None, help="write a rollout recording here (.rrd)")
    p.add_argument("--rerun-episodes", type=int, default=2,
                   help="episodes recorded per run row and split (each labelled in episodes/<i>/source)")
    p.add_argument("--sweep", default=None, choices=sorted(SWEEP_FACTORS), help="transfer sweep factor")
    p.add_argument("--levels", default="0,0.5,1,1.5,2", help="sweep strengths")
    p.add_argument("--attribute", default=None, metavar="SPLIT",
                   help="evaluate the run's training split with one group at a time taken from SPLIT")
    p.add_argument("--num-envs", type=int, default=1, help="parallel worker processes")
    p.add_argument("--weights", default=None,
                   help="actor weights: online, target or online,target (one row each); "
                        "default: the run's eval_weights")
    return p


def _worker(target: _Target | None, expert: str | None, kwargs: dict[str, Any], start: int,
            count: int) -> list[dict]:
    policy, _, _ = _policy_for(target, expert)
    import robo_asym  # noqa: F401  (GL backend before mujoco)
    from robo_asym.evaluation.core import evaluate

    res = evaluate(policy, **{**kwargs, "seed": kwargs["seed"] + start, "episodes": count}, per_episode=True)
    return res["per_episode"]


def _policy_for(target: _Target | None, expert: str | None):
    from robo_asym.evaluation.core import AgentPolicy, ExpertPolicy

    if target is None:
        return ExpertPolicy(expert), None, None
    from robo_asym.deploy.export import load_agent

    agent, cfg, ckpt = load_agent(target.path)
    return AgentPolicy(agent, target.weights), agent, (cfg, ckpt)


def _run_one(target, expert, kwargs, num_envs, recorder=None, record_episodes=0, agent=None) -> dict[str, Any]:
    from robo_asym.evaluation.core import evaluate, summarise

    n = kwargs["episodes"]
    if num_envs <= 1:
        policy, agent_, _ = _policy_for(target, expert)
        q_fn = agent_.critic_value if agent_ is not None else None
        return evaluate(policy, **kwargs, recorder=recorder, record_episodes=record_episodes, q_fn=q_fn)
    chunks, start = [], 0
    per = -(-n // num_envs)
    while start < n:
        chunks.append((start, min(per, n - start)))
        start += per
    ctx = mp.get_context("forkserver")
    with cf.ProcessPoolExecutor(max_workers=num_envs, mp_context=ctx) as pool:
        futs = [pool.submit(_worker, target, expert, kwargs, s, c) for s, c in chunks]
        episodes = [e for f in futs for e in f.result()]
    if recorder is not None and record_episodes:
        policy, agent_, _ = _policy_for(target, expert)
        q_fn = agent_.critic_value if agent_ is not None else None
        evaluate(policy, **{**kwargs, "episodes": min(record_episodes, n)}, recorder=recorder,
                 record_episodes=record_episodes, q_fn=q_fn)
    return summarise(episodes, seed=kwargs["seed"])


def eval_main(argv: Sequence[str]) -> int:
    import sys

    try:
        return _eval(build_parser().parse_args(list(argv)))
    except ValueError as exc:
        print(f"robo-asym eval: error: {exc}", file=sys.stderr)
        return 2


def _eval(args: argparse.Namespace) -> int:
    from robo_asym.envs.tasks import TASKS
    from robo_asym.evaluation.report import bar_chart, markdown_table, sweep_chart, write_markdown
    from robo_asym.randomisation import available_splits
    from robo_asym.train.checkpoint import load_checkpoint

    # ---- validate everything first
    if not args.targets and not args.expert:
        raise ValueError("give at least one run directory / checkpoint, or --expert TASK")
    if args.expert and args.expert not in TASKS:
        raise ValueError(f"unknown expert task {args.expert!r}; valid: {sorted(TASKS)}")
    splits = [s.strip() for s in args.splits.split(",") if s.strip()]
    valid = available_splits()
    bad = [s for s in splits if s not in valid]
    if bad or not splits:
        raise ValueError(f"unknown split(s) {bad}; valid: {valid}")
    if args.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
    if args.num_envs < 1:
        raise ValueError(f"--num-envs must be >= 1, got {args.num_envs}")
    levels: list[float] = []
    if args.sweep:
        try:
            levels = [float(x) for x in args.levels.split(",") if x.strip()]
        except ValueError as exc:
            raise ValueError(f"--levels must be comma-separated numbers, got {args.levels!r}") from exc
        if not levels or any(v < 0 for v in levels):
            raise ValueError(f"--levels must be non-negative numbers, got {args.levels!r}")
    if args.attribute is not None and args.attribute not in valid:
        raise ValueError(f"unknown --attribute split {args.attribute!r}; valid: {valid}")
    if args.rerun and not args.rerun.endswith(".rrd"):
        raise ValueError(f"--rerun must name a .rrd file, got {args.rerun!r}")
    weights = None if args.weights is None else [w.strip() for w in args.weights.split(",") if w.strip()]
    if weights is not None:
        from robo_asym.algorithms.config import ACTOR_WEIGHTS

        if not weights or set(weights) - set(ACTOR_WEIGHTS) or len(set(weights)) < len(weights):
            raise ValueError(f"--weights must be distinct names from {list(ACTOR_WEIGHTS)}, got {args.weights!r}")
        if not args.targets:
            raise ValueError("--weights applies to trained runs; the scripted expert has none")
    entries: list[tuple[str, _Target | None, str | None, dict]] = []  # (name, target, expert, train config)
    tasks = set()
    for t in args.targets:
        ck = load_checkpoint(t)  # missing / corrupt / foreign checkpoints fail here, before any episode
        import robo_asym

        if ck.get("version") != robo_asym.__version__:
            raise ValueError(f"{t}: checkpoint from robo_asym {ck.get('version')}, this is {robo_asym.__version__}")
        run_weights = weights or [ck["config"].get("eval_weights", "online")]
        for w in run_weights:
            name = (Path(t).name or t) + (f":{w}" if len(run_weights) > 1 else "")
            entries.append((name, _Target(str(ck["path"]), w), None, ck["config"]))
        tasks.add(ck["config"]["task"])
    if args.expert:
        entries.append((f"expert:{args.expert}", None, args.expert, {"task": args.expert, "image_size": 84,
                                                                      "camera": "front"}))
        tasks.add(args.expert)
    if len(tasks) > 1:
        raise ValueError(f"runs are from different tasks {sorted(tasks)}; compare runs of one task")
    plan = _attribution_plan(entries, args.attribute) if args.attribute else {}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    recorder = None
    if args.rerun:
        from robo_asym.evaluation.recording import RolloutRecorder

        recorder = RolloutRecorder(args.rerun)
    report: dict[str, Any] = {"seed": args.seed, "episodes": args.episodes, "revision": git_revision(), "runs": {}}
    try:
        for name, target, expert, cfg in entries:
            base = _env_kwargs(cfg, target, args)
            res_splits = {}
            for split in splits:
                if recorder is not None:
                    recorder.set_source(run=name, weights=target.weights if target else "expert", split=split)
                res_splits[split] = _run_one(target, expert, {**base, "split": split}, args.num_envs,
                                             recorder, args.rerun_episodes)
                r = res_splits[split]
                print(f"{name:>24} {split:>8}: success {r['success_rate']:.2f} "
                      f"[{r['ci95'][0]:.2f}, {r['ci95'][1]:.2f}]  final dist {r['mean_final_distance']:.3f} m")
            report["runs"][name] = {"checkpoint": target and target.path, "weights": target and target.weights,
                                    "config": cfg, "splits": res_splits}
        if len(entries) == 1:
            only = report["runs"][entries[0][0]]
            report.update(splits=only["splits"], checkpoint=only["checkpoint"], weights=only["weights"],
                          config=only["config"])
        table = {n: r["splits"] for n, r in report["runs"].items()}
        atomic_write_json(out / "eval.json", report)
        write_markdown(out / "eval.md", f"# Evaluation (seed {args.seed}, {args.episodes} episodes per split)\n\n"
                       + markdown_table(table))
        bar_chart(table, out / "eval.png")
        if args.sweep:
            curves: dict[str, list] = {}
            for name, target, expert, cfg in entries:
                base = _env_kwargs(cfg, target, args)
                pts = []
                for level in levels:
                    kw = {**base, "split": "train"}
                    if args.sweep == "strength":
                        kw["strength"] = level
                    else:
                        kw["group_strength"] = {g: level for g in SWEEP_FACTORS[args.sweep]}
                    r = _run_one(target, expert, kw, args.num_envs)
                    print(f"{name:>24} {args.sweep}={level:<4}: success {r['success_rate']:.2f}")
                    pts.append((level, r))
                curves[name] = pts
            atomic_write_json(out / f"sweep_{args.sweep}.json", {
                "factor": args.sweep, "groups": list(SWEEP_FACTORS[args.sweep]) or "all", "levels": levels,
                "seed": args.seed, "episodes": args.episodes,
                "runs": {n: [{"level": lv, **r} for lv, r in pts] for n, pts in curves.items()},
            })
            sweep_chart(args.sweep, curves, out / f"sweep_{args.sweep}.png")
        if args.attribute:
            _attribute(entries, plan, args, out)
    finally:
        if recorder is not None:
            recorder.close()
    print(f"wrote {out / 'eval.json'}, {out / 'eval.md'}, {out / 'eval.png'}"
          + (f", {args.rerun}" if args.rerun else ""))
    return 0


def _attribution_plan(entries: list, donor: str) -> dict[str, tuple[str, list[str]]]:
    """Run name -> (its training split, the groups ``donor`` randomises differently); checked up front."""
    from robo_asym.randomisation import differing_groups

    plan = {}
    for name, _, _, cfg in entries:
        base_split = cfg.get("randomization", "train")
        base_split = base_split if isinstance(base_split, str) else "train"
        groups = differing_groups(base_split, donor)
        if not groups:
            raise ValueError(f"split {donor!r} randomises every group as {base_split!r} does: nothing to attribute")
        plan[name] = (base_split, groups)
    return plan


def _attribute(entries: list, plan: dict[str, tuple[str, list[str]]], args: argparse.Namespace, out: Path) -> None:
    """Per run: its training split with each differing group swapped in from ``args.attribute``."""
    from robo_asym.evaluation.report import write_markdown
    from robo_asym.randomisation import swap_groups

    donor = args.attribute
    runs: dict[str, dict[str, Any]] = {}
    for name, target, expert, cfg in entries:
        base_split, groups = plan[name]
        base = _env_kwargs(cfg, target, args)
        rows = {}
        for label, swap in [(base_split, None), *((f"{g} from {donor}", [g]) for g in groups), (donor, groups)]:
            split = base_split if swap is None else swap_groups(base_split, donor, swap)
            rows[label] = _run_one(target, expert, {**base, "split": split}, args.num_envs)
            r = rows[label]
            print(f"{name:>24} {label:>22}: success {r['success_rate']:.2f} [{r['ci95'][0]:.2f}, {r['ci95'][1]:.2f}]")
        runs[name] = {"base": base_split, "groups": groups, "rows": rows}
    atomic_write_json(out / f"attribute_{donor}.json", {"donor": donor, "seed": args.seed,
                                                        "episodes": args.episodes, "runs": runs})
    text = (f"# Transfer attribution to {donor} (seed {args.seed}, {args.episodes} episodes per row)\n\n"
            "Each row but the first and last is the run's training split with one group from "
            f"{donor}; the last takes all of them from {donor}.\n")
    for name, r in runs.items():
        text += f"\n## {name}\n\n| split | success (95% CI) | final dist (m) |\n|---|---|---|\n"
        text += "".join(f"| {label} | {v['success_rate']:.2f} [{v['ci95'][0]:.2f}, {v['ci95'][1]:.2f}] "
                        f"(n={v['episodes']}) | {v['mean_final_distance']:.3f} |\n" for label, v in r["rows"].items())
    write_markdown(out / f"attribute_{donor}.md", text)


def _env_kwargs(cfg: dict, target: _Target | None, args: argparse.Namespace) -> dict[str, Any]:
    agent = cfg.get("agent", {})
    pixels = target is not None and (agent.get("actor") != "state" or agent.get("critic") != "state")
    return {
        "task": cfg["task"],
        "episodes": args.episodes,
        "seed": args.seed,
        "image_size": cfg.get("image_size", 84),
        "camera": cfg.get("camera", "front"),
        "obs_mode": "pixels" if (pixels or args.rerun) else "state",
    }
