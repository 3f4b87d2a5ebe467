"""``robo-asym eval``: success per randomisation split (with 95% Wilson intervals), transfer sweeps,
attribution of a transfer gap to randomisation groups, several runs side by side, the scripted
expert as a reference row, rerun recordings. Runs that are seeds of one configuration (their configs
differ only in the seed and in how they were run) are also reported together: mean over seeds with a
Student-t interval, and all their episodes pooled (eval.json's ``across_seeds``, eval_seeds.png).

Each run is evaluated in the world it was trained in: its own :class:`~robo_asym.envs.EnvConfig`
(task, camera, image size, strength and group strengths, flicker, a percept actor's percept errors), with
only the randomisation split changed per split (eval/percept_noise.py scores a percept run at other
errors). ``--flicker`` and ``--strength`` override those values for every row (the
scripted expert's reference row otherwise uses 84 px images from the front camera). ``eval.json``
records the env config each row ran in.

``--attribute heldout`` answers "which of heldout's changes breaks the policy?": for every group
(texture, colour, lighting, camera, ...) that heldout randomises differently from the run's training
split, it evaluates the training split with only that group taken from heldout.

An exported policy (``robo-asym export``) is evaluated through ``robo_asym.Policy``, exactly what would run
on the robot, in the training world its metadata records.

``--weights online,target`` evaluates each run with its trained actor and with the Polyak-averaged
target actor side by side (default: the weights the run names in ``eval_weights``).

Every input is checked, and every checkpoint loaded (once), before any episode runs; outputs are
written atomically.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import contextlib
import math
import multiprocessing as mp
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

from robo_asym.envs.config import EnvConfig
from robo_asym.io import atomic_write_json, git_revision, machine_info
from robo_asym.randomisation import sweep_factors

#: sweep factor -> randomisation groups scaled by the level (others stay as in ``train``).
SWEEP_FACTORS: dict[str, tuple[str, ...]] = sweep_factors()
#: The scripted expert's reference row: the images a pixel run would see by default.
EXPERT_IMAGE_SIZE, EXPERT_CAMERA = 84, "front"


class _Target(NamedTuple):
    """A checkpoint (or an exported policy file) to evaluate and the actor weights to act with."""

    path: str
    weights: str
    exported: bool = False
    """An exported policy (``robo-asym export``): it runs through ``robo_asym.Policy``, exactly as on a
    robot; its weights are the ones it was exported with."""


class _Entry(NamedTuple):
    """One row of the report: a run's actor (or the scripted expert) and the world it is evaluated in."""

    name: str
    target: _Target | None
    expert: str | None
    config: dict[str, Any]
    """The run's training config as saved (for the expert: its env options)."""
    env: EnvConfig
    """The run's training world with the CLI's overrides; each split row replaces only the split."""
    agent: Any
    """The loaded agent (one per checkpoint, shared by its weight rows); None for the expert and for
    exported policies."""
    env_steps: int | None = None
    """How many env steps the run had trained for at its checkpoint (None: the expert, exported files)."""
    perception: Any = None
    """A run trained on a perception module's estimates (TrainConfig.percept_module): that module, loaded; its
    actor then acts on the module's reading of each camera frame, as in training."""


class EvalPlan(NamedTuple):
    """Everything ``robo-asym eval`` will do, validated (and every checkpoint loaded) up front."""

    entries: tuple[_Entry, ...]
    splits: tuple[str, ...]
    episodes: int
    seed: int
    num_envs: int
    overrides: dict[str, float]
    """EnvConfig fields given on the command line (--flicker, --strength), applied to every row."""
    sweep: str | None
    levels: tuple[float, ...]
    attribute: str | None
    attribution: dict[str, tuple[Any, list[str]]]
    """Run name -> (its training split, the groups ``attribute`` randomises differently)."""
    out: Path
    rerun: str | None
    rerun_episodes: int
    backend: str = "local"
    """``local`` (this process, or ``num_envs`` worker processes) or ``ray`` (``num_workers`` Ray actors)."""
    ray_address: str | None = None
    num_workers: int = 2


def build_parser() -> argparse.ArgumentParser:
    from robo_asym.cli import plain_help
    from robo_asym.envs.tasks import TASKS
    from robo_asym.randomisation import available_splits

    splits = ", ".join(available_splits())
    p = argparse.ArgumentParser(prog="robo-asym eval", description=plain_help(__doc__),
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("targets", nargs="*",
                   help="run directories, checkpoint files or exported policies (policy.pt from robo-asym export; "
                        "evaluated through robo_asym.Policy, as on the robot); several: side by side")
    p.add_argument("--expert", default=None, metavar="TASK",
                   help=f"also evaluate the scripted expert of TASK ({', '.join(sorted(TASKS))}) as a reference row")
    p.add_argument("--splits", default="none,train,heldout",
                   help=f"comma-separated randomisation splits, of: {splits} (default: %(default)s)")
    p.add_argument("--episodes", type=int, default=50,
                   help="episodes per split (and per sweep level) (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0,
                   help="episode i uses env seed seed+i, the same layouts on every split (default: %(default)s)")
    p.add_argument("--out", required=True, help="output folder: eval.json, eval.md, eval.png, sweep_*.png/json")
    p.add_argument("--rerun", default=None, metavar="FILE.rrd", help="write a rollout recording here (.rrd)")
    p.add_argument("--rerun-episodes", type=int, default=2,
                   help="episodes recorded per run row and split (each labelled in episodes/<i>/source) "
                        "(default: %(default)s)")
    p.add_argument("--sweep", default=None, choices=sorted(SWEEP_FACTORS), help="transfer sweep factor")
    p.add_argument("--levels", default="0,0.5,1,1.5,2",
                   help="sweep strengths, comma-separated (1: the train range) (default: %(default)s)")
    p.add_argument("--attribute", default=None, metavar="SPLIT",
                   help="evaluate the run's training split with one group at a time taken from SPLIT")
    p.add_argument("--num-envs", type=int, default=1, help="parallel worker processes (default: %(default)s)")
    p.add_argument("--backend", default="local", choices=("local", "ray"),
                   help="local: this process (or --num-envs processes); ray: --num-workers Ray actors, each "
                        "with its own env and renderer, same figures (default: %(default)s)")
    p.add_argument("--ray-address", default=None, metavar="auto|HOST:PORT",
                   help="with --backend ray: join this cluster (default: start a local Ray and shut it down)")
    p.add_argument("--num-workers", type=int, default=2, help="with --backend ray: Ray actors (default: %(default)s)")
    p.add_argument("--weights", default=None,
                   help="actor weights: online, target or online,target (one row each); "
                        "default: the run's eval_weights")
    p.add_argument("--splits-file", default=None, metavar="FILE",
                   help="add the randomisation splits of FILE (JSON, the schema of assets/splits/splits.json): "
                        "their names become valid in --splits and --attribute")
    p.add_argument("--flicker", type=float, default=None, metavar="P",
                   help="probability per step that the actor's image is blanked, for every row "
                        "(default: each run's own training value; the expert: 0)")
    p.add_argument("--strength", type=float, default=None, metavar="S",
                   help="global randomisation strength for every row (default: each run's own; the expert: 1)")
    return p


def eval_main(argv: Sequence[str]) -> int:
    import sys

    try:
        return execute(validate(build_parser().parse_args(list(argv))))
    except (ValueError, ImportError, ConnectionError) as exc:  # ImportError: the ray extra is missing
        print(f"robo-asym eval: error: {exc}", file=sys.stderr)
        return 2


# ---------------------------------------------------------------------------------------------- validation
def validate(args: argparse.Namespace) -> EvalPlan:
    """Check every input and load every checkpoint (once); raises ValueError before any episode runs."""
    if args.splits_file:
        from robo_asym.randomisation import load_splits

        load_splits(args.splits_file)
    splits = _check_rows(args)
    levels = _parse_levels(args) if args.sweep else []
    from robo_asym.randomisation import available_splits

    if args.attribute is not None and args.attribute not in available_splits():
        raise ValueError(f"unknown --attribute split {args.attribute!r}; valid: {available_splits()}")
    if args.rerun and not args.rerun.endswith(".rrd"):
        raise ValueError(f"--rerun must name a .rrd file, got {args.rerun!r}")
    overrides = _parse_overrides(args)
    weights = _parse_weights(args)
    entries = _load_runs(args.targets, weights, overrides, bool(args.rerun))
    if args.expert:
        entries.append(_expert_entry(args.expert, overrides, bool(args.rerun)))
    tasks = {e.env.task for e in entries}
    if len(tasks) > 1:
        raise ValueError(f"runs are from different tasks {sorted(tasks)}; compare runs of one task")
    attribution = _attribution_plan(entries, args.attribute) if args.attribute else {}
    return EvalPlan(
        entries=tuple(entries), splits=tuple(splits), episodes=args.episodes, seed=args.seed,
        num_envs=args.num_envs, overrides=overrides, sweep=args.sweep, levels=tuple(levels),
        attribute=args.attribute, attribution=attribution, out=Path(args.out), rerun=args.rerun,
        rerun_episodes=args.rerun_episodes, backend=args.backend, ray_address=args.ray_address,
        num_workers=args.num_workers,
    )


def _check_rows(args: argparse.Namespace) -> list[str]:
    """Targets / expert, splits, episode and worker counts; returns the splits."""
    from robo_asym.envs.tasks import TASKS
    from robo_asym.randomisation import available_splits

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
    if args.backend == "ray":
        from robo_asym.distributed.session import check_address, require_ray

        if args.num_workers < 1:
            raise ValueError(f"--num-workers must be >= 1, got {args.num_workers}")
        if args.num_envs != 1:
            raise ValueError("--num-envs is for the local backend; with --backend ray give --num-workers")
        check_address(args.ray_address)
        require_ray()
    elif args.ray_address is not None:
        raise ValueError("--ray-address needs --backend ray")
    return splits


def _parse_levels(args: argparse.Namespace) -> list[float]:
    try:
        levels = [float(x) for x in args.levels.split(",") if x.strip()]
    except ValueError as exc:
        raise ValueError(f"--levels must be comma-separated numbers, got {args.levels!r}") from exc
    if not levels or any(not (math.isfinite(v) and v >= 0) for v in levels):
        raise ValueError(f"--levels must be non-negative numbers, got {args.levels!r}")
    return levels


def _parse_overrides(args: argparse.Namespace) -> dict[str, float]:
    """--flicker / --strength as EnvConfig fields (only those given), checked by EnvConfig itself."""
    overrides = {k: float(v) for k, v in (("flicker", args.flicker), ("strength", args.strength)) if v is not None}
    try:
        EnvConfig(**overrides)
    except ValueError as exc:
        raise ValueError(f"--{exc}") from None  # EnvConfig names the field: "--flicker must be ..."
    return overrides


def _parse_weights(args: argparse.Namespace) -> list[str] | None:
    if args.weights is None:
        return None
    from robo_asym.algorithms.config import ACTOR_WEIGHTS

    weights = [w.strip() for w in args.weights.split(",") if w.strip()]
    if not weights or set(weights) - set(ACTOR_WEIGHTS) or len(set(weights)) < len(weights):
        raise ValueError(f"--weights must be distinct names from {list(ACTOR_WEIGHTS)}, got {args.weights!r}")
    if not args.targets:
        raise ValueError("--weights applies to trained runs; the scripted expert has none")
    return weights


def _load_runs(targets: Sequence[str], weights: list[str] | None, overrides: dict[str, float],
               record: bool) -> list[_Entry]:
    """One entry per run and actor weights, each with the run's loaded agent and its training world."""
    from robo_asym.deploy.export import load_agent
    from robo_asym.deploy.policy import is_policy_file

    entries = []
    for t in targets:
        if is_policy_file(t):
            if weights is not None:
                raise ValueError(f"{t} is an exported policy: its weights were fixed at export; drop --weights "
                                 "or evaluate the run directory")
            entries.append(_exported_entry(t, overrides))
            continue
        # missing / corrupt / foreign / incompatible checkpoints fail here, before any episode
        agent, cfg, ckpt = load_agent(t)
        perception = _run_perception(cfg, ckpt)
        # a recording shows the camera image, except for a percept actor (a pixel env has no percept); on a
        # perception module's estimates the env renders the image the module reads
        mode = "pixels" if perception is not None else \
            cfg.obs_mode if cfg.obs_mode != "state" else "pixels" if record else "state"
        env = cfg.env.replace(obs_mode=mode, **overrides)
        run_weights = weights or [cfg.eval_weights]
        for w in run_weights:
            name = (Path(t).name or t) + (f":{w}" if len(run_weights) > 1 else "")
            entries.append(_Entry(name, _Target(str(ckpt["path"]), w), None, ckpt["config"], env, agent,
                                  ckpt.get("env_steps"), perception))
    return entries


def _run_perception(cfg: Any, ckpt: dict[str, Any]) -> Any:
    """The run's perception module (TrainConfig.percept_module), checked against the file it trained with;
    None for a run on the simulator's percept or images."""
    if not cfg.percept_module:
        return None
    from robo_asym.deploy.export import run_perception

    return run_perception(cfg, ckpt.get("percept_module_sha256", ""))


def _agent_policy(agent: Any, weights: str, perception: Any):
    from robo_asym.evaluation.core import AgentPolicy, ModulePerceptPolicy

    policy = AgentPolicy(agent, weights)
    return policy if perception is None else ModulePerceptPolicy(policy, perception)


def _exported_entry(path: str, overrides: dict[str, float]) -> _Entry:
    """An exported policy, evaluated in the training world its metadata records."""
    from robo_asym.deploy import Policy

    meta = Policy.load(path).meta
    if meta.env is None:
        raise ValueError(f"{path} was exported before policies recorded their training world; export it again "
                         "from its run directory")
    env = EnvConfig.from_dict(meta.env).replace(obs_mode="pixels", **overrides)
    name = Path(path).name
    return _Entry(name, _Target(str(path), meta.weights, exported=True), None, {"policy": meta.__dict__}, env, None)


def _expert_entry(task: str, overrides: dict[str, float], record: bool) -> _Entry:
    env = EnvConfig(task=task, image_size=EXPERT_IMAGE_SIZE, camera=EXPERT_CAMERA,
                    obs_mode="pixels" if record else "state", **overrides)
    config = {"task": task, "image_size": EXPERT_IMAGE_SIZE, "camera": EXPERT_CAMERA}
    return _Entry(f"expert:{task}", None, task, config, env, None)


def _attribution_plan(entries: Sequence[_Entry], donor: str) -> dict[str, tuple[Any, list[str]]]:
    """Run name -> (its training split, the groups ``donor`` randomises differently); checked up front."""
    from robo_asym.randomisation import differing_groups

    plan = {}
    for e in entries:
        # a registered split by name; a run trained on a Split / dict spec keeps its resolved Split
        base = e.env.randomization if isinstance(e.env.randomization, str) else e.env.split
        groups = differing_groups(base, donor)
        if not groups:
            raise ValueError(f"split {donor!r} randomises every group as {e.env.split_name!r} does: "
                             "nothing to attribute")
        plan[e.name] = (base, groups)
    return plan


# ---------------------------------------------------------------------------------------------- rollouts
class _DeployedPolicy:
    """An exported policy behind the rollout interface: each step goes through ``robo_asym.Policy.act``
    with the env's RGB frame, proprio and goal, as a robot loop would call it (batch size 1)."""

    def __init__(self, path: str) -> None:
        from robo_asym.deploy import Policy

        self.policy = Policy.load(path)

    def reset(self, batch_size: int) -> None:
        if batch_size != 1:
            raise ValueError(f"an exported policy runs one episode at a time, got batch size {batch_size}")
        self.policy.reset()

    def act(self, obs: dict, first) -> Any:
        import numpy as np

        if first[0]:
            self.policy.reset()
        action = self.policy.act(obs["image"][0], obs["proprio"][0], obs["desired_goal"][0], color="rgb")
        return np.asarray(action)[None]


def _policy(entry: _Entry):
    from robo_asym.evaluation.core import ExpertPolicy

    if entry.target is not None and entry.target.exported:
        return _DeployedPolicy(entry.target.path)
    if entry.agent is None:
        return ExpertPolicy(entry.expert)
    return _agent_policy(entry.agent, entry.target.weights, entry.perception)


def _policy_for(target: _Target | None, expert: str | None):
    """A worker process's own policy (it loads the checkpoint itself)."""
    from robo_asym.evaluation.core import ExpertPolicy

    if target is None:
        return ExpertPolicy(expert)
    if target.exported:
        return _DeployedPolicy(target.path)
    from robo_asym.deploy.export import load_agent

    agent, cfg, ckpt = load_agent(target.path)
    return _agent_policy(agent, target.weights, _run_perception(cfg, ckpt))


def _worker(target: _Target | None, expert: str | None, env: EnvConfig, seed: int, start: int,
            count: int) -> list[dict]:
    """Episodes ``start .. start+count`` in a worker process; ``env`` carries its resolved Split."""
    policy = _policy_for(target, expert)
    import robo_asym  # noqa: F401  (GL backend before mujoco)
    from robo_asym.evaluation.core import evaluate

    return evaluate(policy, env, episodes=count, seed=seed + start, per_episode=True)["per_episode"]


def _parallel_episodes(entry: _Entry, env: EnvConfig, episodes: int, seed: int, num_envs: int) -> list[dict]:
    # a split registered or built in this process only (run time, attribution swaps) travels whole
    env = env.replace(randomization=env.split)
    per = -(-episodes // num_envs)
    chunks = [(s, min(per, episodes - s)) for s in range(0, episodes, per)]
    ctx = mp.get_context("forkserver")
    with cf.ProcessPoolExecutor(max_workers=num_envs, mp_context=ctx) as pool:
        futs = [pool.submit(_worker, entry.target, entry.expert, env, seed, s, c) for s, c in chunks]
        return [e for f in futs for e in f.result()]


def _run_one(entry: _Entry, env: EnvConfig, plan: EvalPlan, recorder=None, record_episodes: int = 0,
             ray_eval=None) -> dict:
    """``plan.episodes`` episodes of ``entry``'s policy in ``env`` (in ``plan.num_envs`` processes, or on
    ``ray_eval``'s actors)."""
    from robo_asym.evaluation.core import evaluate, summarise

    q_fn = entry.agent.critic_value if entry.agent is not None else None
    if entry.perception is not None:  # the recorded steps hold the image: the module reads them again
        from robo_asym.evaluation.core import module_q_fn

        q_fn = module_q_fn(q_fn, entry.perception)
    if ray_eval is not None:
        rows = ray_eval.episodes(entry.name, entry.target, entry.expert, env, plan.episodes, plan.seed)
    elif plan.num_envs <= 1:
        return evaluate(_policy(entry), env, episodes=plan.episodes, seed=plan.seed, recorder=recorder,
                        record_episodes=record_episodes, q_fn=q_fn)
    else:
        rows = _parallel_episodes(entry, env, plan.episodes, plan.seed, plan.num_envs)
    if recorder is not None and record_episodes:
        evaluate(_policy(entry), env, episodes=min(record_episodes, plan.episodes), seed=plan.seed,
                 recorder=recorder, record_episodes=record_episodes, q_fn=q_fn)
    return summarise(rows, seed=plan.seed)


# ---------------------------------------------------------------------------------------------- execution
def execute(plan: EvalPlan) -> int:
    """Run every row of ``plan`` and write eval.json / eval.md / eval.png (and sweep_*, attribute_*)."""
    plan.out.mkdir(parents=True, exist_ok=True)
    with contextlib.ExitStack() as stack:
        ray_eval = None
        if plan.backend == "ray":
            from robo_asym.distributed.evaluation import RayEvaluator
            from robo_asym.distributed.session import ray_session

            stack.enter_context(ray_session(plan.ray_address))
            ray_eval = RayEvaluator(plan.num_workers)
            stack.callback(ray_eval.close)
        recorder = None
        if plan.rerun:
            from robo_asym.evaluation.recording import RolloutRecorder

            recorder = RolloutRecorder(plan.rerun)
            stack.callback(recorder.close)
        written = _write_report(plan, _split_rows(plan, recorder, ray_eval))
        if plan.sweep:
            _sweep(plan, ray_eval)
        if plan.attribute:
            _attribute(plan, ray_eval)
    print("wrote " + ", ".join(str(p) for p in written) + (f", {plan.rerun}" if plan.rerun else ""))
    return 0


def _split_rows(plan: EvalPlan, recorder, ray_eval=None) -> dict[str, Any]:
    """The eval.json report: every entry on every split, each in its own world with that split."""
    from robo_asym.evaluation.core import events_line

    report: dict[str, Any] = {"seed": plan.seed, "episodes": plan.episodes, "overrides": plan.overrides,
                              "revision": git_revision(), "machine": machine_info(), "runs": {}}
    for e in plan.entries:
        results, envs = {}, {}
        for split in plan.splits:
            env = e.env.replace(randomization=split)
            if recorder is not None:
                recorder.set_source(run=e.name, weights=e.target.weights if e.target else "expert", split=split)
            results[split] = r = _run_one(e, env, plan, recorder, plan.rerun_episodes, ray_eval)
            envs[split] = env.to_dict()
            events = events_line(r)
            print(f"{e.name:>24} {split:>8}: success {r['success_rate']:.2f} "
                  f"[{r['ci95'][0]:.2f}, {r['ci95'][1]:.2f}]  final dist {r['mean_final_distance']:.3f} m"
                  + (f"  ({events})" if events else ""))
        report["runs"][e.name] = {"checkpoint": e.target and e.target.path, "weights": e.target and e.target.weights,
                                  "config": e.config, "env_steps": e.env_steps, "env": envs,
                                  "splits": results}
    if len(plan.entries) == 1:
        only = report["runs"][plan.entries[0].name]
        report.update(splits=only["splits"], checkpoint=only["checkpoint"], weights=only["weights"],
                      config=only["config"], env=only["env"])
    return report


def _write_report(plan: EvalPlan, report: dict[str, Any]) -> list[Path]:
    """eval.json, eval.md and eval.png (and, with seeds of one configuration, eval_seeds.png); returns
    the paths written."""
    from robo_asym.evaluation.core import across_seeds, events_line
    from robo_asym.evaluation.report import bar_chart, markdown_table, run_label, seeds_table, write_markdown

    table = {n: r["splits"] for n, r in report["runs"].items()}
    # the chart's legend says what each run is (critic, recipe, seed), not only its directory name
    legend = {(f"{n}: {run_label(r['config'])}" if (r.get("config") or {}).get("agent") else n): r["splits"]
              for n, r in report["runs"].items()}
    events = [f"- {n}, {s}: {line}" for n, splits in table.items() for s, r in splits.items()
              if (line := events_line(r))]
    report["across_seeds"] = groups = across_seeds(report["runs"])
    title = f"Evaluation (seed {plan.seed}, {plan.episodes} episodes per split)"
    text = f"# {title}\n\n" + markdown_table(table)
    if events:
        text += "\n## Task events\n\n" + "\n".join(events) + "\n"
    out = plan.out
    written = [out / "eval.json", out / "eval.md", out / "eval.png"]
    if groups:
        seeds_md = seeds_table(groups)
        text += ("\n## Across training seeds\n\nRuns whose configs differ only in the seed (and in how they were run: "
                 "threads, logging, in-run evaluation), at the same env steps, evaluated on the same episodes.\n\n"
                 + seeds_md)
        print("\nacross training seeds:\n" + seeds_md, end="")
        bar_chart({label: g["splits"] for label, g in groups.items()}, out / "eval_seeds.png",
                  title=f"Across training seeds (eval seed {plan.seed}, {plan.episodes} episodes per split and run)",
                  interval="95% Student-t interval across training seeds")
        written.append(out / "eval_seeds.png")
    atomic_write_json(out / "eval.json", report)
    write_markdown(out / "eval.md", text)
    bar_chart(legend, out / "eval.png", title=title)
    return written


def _sweep_env(base: EnvConfig, factor: str, level: float) -> EnvConfig:
    """The ``train`` split in ``base``'s world with ``factor`` scaled by ``level``."""
    env = base.replace(randomization="train")
    if factor == "strength":
        return env.replace(strength=level)
    return env.replace(group_strength={**env.group_strength, **{g: level for g in SWEEP_FACTORS[factor]}})


def _sweep(plan: EvalPlan, ray_eval=None) -> None:
    """Success per level of ``plan.sweep`` per entry: sweep_<factor>.json and .png."""
    from robo_asym.evaluation.report import sweep_chart

    curves: dict[str, list] = {}
    envs: dict[str, list[dict[str, Any]]] = {}
    for e in plan.entries:
        pts, envs[e.name] = [], []
        for level in plan.levels:
            env = _sweep_env(e.env, plan.sweep, level)
            r = _run_one(e, env, plan, ray_eval=ray_eval)
            print(f"{e.name:>24} {plan.sweep}={level:<4}: success {r['success_rate']:.2f}")
            pts.append((level, r))
            envs[e.name].append(env.to_dict())
        curves[e.name] = pts
    atomic_write_json(plan.out / f"sweep_{plan.sweep}.json", {
        "factor": plan.sweep, "groups": list(SWEEP_FACTORS[plan.sweep]) or "all", "levels": list(plan.levels),
        "seed": plan.seed, "episodes": plan.episodes, "overrides": plan.overrides,
        "runs": {n: [{"level": lv, **r, "env": env} for (lv, r), env in zip(pts, envs[n])]
                 for n, pts in curves.items()},
    })
    sweep_chart(plan.sweep, curves, plan.out / f"sweep_{plan.sweep}.png")


def _attribute(plan: EvalPlan, ray_eval=None) -> None:
    """Per run: its training split with each differing group swapped in from ``plan.attribute``."""
    from robo_asym.randomisation import get_split, swap_groups

    donor = plan.attribute
    runs: dict[str, dict[str, Any]] = {}
    for e in plan.entries:
        base, groups = plan.attribution[e.name]
        base_name = get_split(base).name
        rows = {}
        for label, swap in [(base_name, None), *((f"{g} from {donor}", [g]) for g in groups), (donor, groups)]:
            split = base if swap is None else swap_groups(base, donor, swap)
            rows[label] = r = _run_one(e, e.env.replace(randomization=split), plan, ray_eval=ray_eval)
            print(f"{e.name:>24} {label:>22}: success {r['success_rate']:.2f} [{r['ci95'][0]:.2f}, {r['ci95'][1]:.2f}]")
        runs[e.name] = {"base": base_name, "groups": groups, "env": e.env.replace(randomization=base).to_dict(),
                        "rows": rows}
    atomic_write_json(plan.out / f"attribute_{donor}.json", {"donor": donor, "seed": plan.seed,
                                                             "episodes": plan.episodes, "overrides": plan.overrides,
                                                             "runs": runs})
    _write_attribution_markdown(plan, runs)


def _write_attribution_markdown(plan: EvalPlan, runs: dict[str, dict[str, Any]]) -> None:
    from robo_asym.evaluation.report import write_markdown

    donor = plan.attribute
    text = (f"# Transfer attribution to {donor} (seed {plan.seed}, {plan.episodes} episodes per row)\n\n"
            "Each row but the first and last is the run's training split with one group from "
            f"{donor}; the last takes all of them from {donor}.\n")
    for name, r in runs.items():
        text += f"\n## {name}\n\n| split | success (95% CI) | final dist (m) |\n|---|---|---|\n"
        text += "".join(f"| {label} | {v['success_rate']:.2f} [{v['ci95'][0]:.2f}, {v['ci95'][1]:.2f}] "
                        f"(n={v['episodes']}) | {v['mean_final_distance']:.3f} |\n" for label, v in r["rows"].items())
    write_markdown(plan.out / f"attribute_{donor}.md", text)
