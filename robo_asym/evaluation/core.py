"""Roll a policy out on one randomisation split and summarise: success rate with a 95% Wilson
interval, mean final goal distance, mean return. Deterministic for a given seed and policy."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Protocol

import numpy as np

from robo_asym.envs.config import EnvConfig


def wilson_interval(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """95% Wilson score interval for a binomial proportion (Wilson 1927)."""
    if n <= 0:
        return (0.0, 1.0)
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


# two-sided 95% Student-t quantiles by degrees of freedom (n seeds - 1); beyond 30, the normal's
_T975 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145,
         2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048,
         2.045, 2.042)


def t_interval(values: Sequence[float], bounds: tuple[float, float] | None = (0.0, 1.0)) -> tuple[float, float, float]:
    """Mean and 95% Student-t interval of the mean across seeds, clipped to ``bounds`` (a success rate's
    [0, 1] by default; ``None``: unclipped, e.g. for values); one seed: ``(mean, mean, mean)``."""
    n = len(values)
    if n == 0:
        raise ValueError("no values")
    mean = sum(values) / n
    if n == 1:
        return mean, mean, mean
    sd = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1))
    t = _T975[n - 2] if n - 2 < len(_T975) else 1.960
    half = t * sd / math.sqrt(n)
    lo, hi = mean - half, mean + half
    if bounds is not None:
        lo, hi = max(bounds[0], lo), min(bounds[1], hi)
    return mean, lo, hi


class RolloutPolicy(Protocol):
    def reset(self, batch_size: int) -> None: ...

    def act(self, obs: Mapping[str, np.ndarray], first: np.ndarray) -> np.ndarray: ...


class AgentPolicy:
    """A trained agent's actor, hidden state carried through each episode, no exploration noise.

    ``weights``: ``"online"`` (the trained actor) or ``"target"`` (its Polyak average)."""

    def __init__(self, agent: Any, weights: str = "online") -> None:
        from robo_asym.algorithms.config import check_actor_weights

        self.agent = agent
        self.weights = check_actor_weights(weights)
        self.hidden = None

    def reset(self, batch_size: int) -> None:
        self.hidden = self.agent.initial_hidden(batch_size)

    def act(self, obs: Mapping[str, np.ndarray], first: np.ndarray) -> np.ndarray:
        action, self.hidden = self.agent.act(obs, self.hidden, first, explore=False, weights=self.weights)
        return action


class ModulePerceptPolicy:
    """A percept policy acting on pixel observations: before ``policy`` acts, ``module``
    (:class:`robo_asym.deploy.export.PerceptionModule`) sets each batch's ``percept`` to its estimate of the
    block, read off the camera image, as in a run trained with ``percept_module`` (TrainConfig)."""

    def __init__(self, policy: RolloutPolicy, module: Any) -> None:
        self.policy, self.module = policy, module

    def reset(self, batch_size: int) -> None:
        self.policy.reset(batch_size)

    def act(self, obs: Mapping[str, np.ndarray], first: np.ndarray) -> np.ndarray:
        return self.policy.act(self.module.with_percept(obs), first)


def module_q_fn(critic_value: Callable[[Mapping[str, np.ndarray], np.ndarray], np.ndarray],
                module: Any) -> Callable[[Mapping[str, np.ndarray], np.ndarray], np.ndarray]:
    """``critic_value`` (an :func:`evaluate` ``q_fn``) over a recorded episode of pixel observations
    (key -> ``(1, T+1, ...)``), with ``module``'s estimate at every step as the ``percept`` its actor read."""

    def q_fn(obs_seq: Mapping[str, np.ndarray], actions: np.ndarray) -> np.ndarray:
        seq = module.with_percept({k: v[0] for k, v in obs_seq.items()})
        return critic_value({k: v[None] for k, v in seq.items()}, actions)

    return q_fn


class ExpertPolicy:
    """Scripted experts (one per parallel episode) behind the same interface."""

    def __init__(self, task: str) -> None:
        from robo_asym.experts import scripted

        self.task = task
        self.experts: list = []
        self._make = lambda: scripted(task)

    def reset(self, batch_size: int) -> None:
        self.experts = [self._make() for _ in range(batch_size)]
        for e in self.experts:
            e.reset()

    def act(self, obs: Mapping[str, np.ndarray], first: np.ndarray) -> np.ndarray:
        return np.stack([e.act({k: v[i] for k, v in obs.items()}) for i, e in enumerate(self.experts)])

    def executed(self, actions: np.ndarray) -> None:
        """The ``(K, A)`` actions the envs were sent after :meth:`act`, when they were not the experts'
        own (DAgger's student, demonstration noise): the experts' memories (latency detection) follow them."""
        actions = np.asarray(actions)
        if actions.ndim != 2 or len(actions) != len(self.experts):
            raise ValueError(f"executed got actions of shape {actions.shape} for {len(self.experts)} experts; "
                             "expected (K, action_dim) after reset(K)")
        for e, a in zip(self.experts, actions, strict=True):
            e.executed(a)


def evaluate(
    policy: RolloutPolicy,
    env: EnvConfig,
    *,
    episodes: int,
    seed: int,
    recorder: Any | None = None,
    record_episodes: int = 0,
    q_fn: Callable[[Mapping[str, np.ndarray], np.ndarray], np.ndarray] | None = None,
    per_episode: bool = False,
    make_env: Callable[[], Any] | None = None,
) -> dict[str, Any]:
    """Run ``episodes`` episodes in the world ``env``; episode ``i`` uses env seed ``seed + i`` (paired
    across splits: the same seeds give the same object and goal layouts under every split).

    With a ``recorder`` (:class:`~robo_asym.evaluation.recording.RolloutRecorder`) the first
    ``record_episodes`` episodes are recorded; ``q_fn(obs_seq, actions) -> (T,)`` gives the critic's
    value of the taken actions (``obs_seq``: key -> (1, T+1, ...), actions (1, T, A)).
    ``make_env()`` replaces ``robo_asym.make(env)`` (e.g. another simulator behind the same observation
    keys); ``env`` then only names the task.
    """
    import robo_asym

    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if not isinstance(env, EnvConfig):
        raise ValueError(f"env must be an EnvConfig, got {type(env).__name__}")
    env = make_env() if make_env is not None else robo_asym.make(env)
    rows: list[dict[str, Any]] = []
    try:
        for ep in range(episodes):
            record = recorder is not None and ep < record_episodes
            rows.append(_run_episode(policy, env, seed + ep, recorder if record else None, q_fn))
    finally:
        env.close()
    out = summarise(rows, seed=seed)
    if per_episode:
        out["per_episode"] = rows
    return out


def _run_episode(
    policy: RolloutPolicy,
    env: Any,
    seed: int,
    recorder: Any | None,
    q_fn: Callable[[Mapping[str, np.ndarray], np.ndarray], np.ndarray] | None,
) -> dict[str, Any]:
    """Roll out one episode from ``env.reset(seed=seed)``, recorded if a ``recorder`` is given;
    return its row (seed, success, final_distance, return)."""
    obs, info = env.reset(seed=seed)
    policy.reset(1)
    first = np.ones(1, dtype=bool)
    ret, done = 0.0, False
    recording = _EpisodeRecording(recorder, env, obs, info) if recorder is not None else None
    while not done:
        action = policy.act({k: v[None] for k, v in obs.items()}, first)[0]
        obs, r, term, trunc, info = env.step(action)
        if recording is not None:
            recording.step(env, action, r, obs, info)
        first[:] = False
        ret += r
        done = term or trunc
    if recording is not None:
        recording.end(q_fn)
    events = getattr(getattr(env, "unwrapped", env), "episode_events", None)  # another simulator may lack it
    return {
        "seed": seed,
        "success": float(info["is_success"]),
        "final_distance": float(np.linalg.norm(obs["achieved_goal"] - obs["desired_goal"])),
        "return": ret,
        **(events() if events is not None else {}),
    }


class _EpisodeRecording:
    """One episode being written to a recorder, keeping the observations and actions ``q_fn`` needs."""

    def __init__(self, recorder: Any, env: Any, obs: Mapping[str, np.ndarray], info: Mapping[str, Any]) -> None:
        self.recorder = recorder
        recorder.begin_episode(env, obs, info)
        self.seq: dict[str, list[np.ndarray]] = {k: [v] for k, v in obs.items()}
        self.acts: list[np.ndarray] = []

    def step(self, env: Any, action: np.ndarray, reward: float, obs: Mapping[str, np.ndarray],
             info: Mapping[str, Any]) -> None:
        self.recorder.step(env, action, reward, obs, info)
        self.acts.append(np.asarray(action, dtype=np.float32))
        for k, v in obs.items():
            self.seq[k].append(v)

    def end(self, q_fn: Callable[[Mapping[str, np.ndarray], np.ndarray], np.ndarray] | None) -> None:
        """Log the critic's values of the taken actions (when ``q_fn`` is given) and close the episode."""
        if q_fn is not None:
            q = q_fn({k: np.stack(v)[None] for k, v in self.seq.items()}, np.stack(self.acts)[None])
            self.recorder.log_critic_values(np.asarray(q).reshape(-1))
        self.recorder.end_episode()

#: A block whose centre is this far above its resting height counts as lifted (pick failure modes).
LIFTED_M = 0.01
#: A block whose centre ends this far below its resting height fell off the table.
OFF_TABLE_M = -0.05
#: The 0/1 episode events (``FetchEnv.episode_events``) reported as rates: peek_push's.
RATE_EVENTS = ("peeked", "decoy")
#: How a failed pick_and_place episode ended (:func:`pick_failure`).
PICK_FAILURES = ("never_lifted", "dropped", "held_off_target", "off_table")


def pick_failure(row: Mapping[str, Any]) -> str | None:
    """How a pick_and_place episode failed (None: it succeeded, or the row is not pick's), from its episode
    events: ``off_table`` (the block ended below the table top: knocked off), ``never_lifted`` (never
    LIFTED_M off the table while both fingers touched it: no grasp, or one that never lifted it; a block
    tipped or bounced without a grasp counts here), ``held_off_target`` (both fingers on it at the end,
    away from the goal: the wrong place or height) or ``dropped`` (lifted in a grasp, then let go)."""
    if row["success"] or "goal_height_m" not in row:
        return None
    if row["final_lift_m"] < OFF_TABLE_M:
        return "off_table"
    if row["max_grasped_lift_m"] < LIFTED_M:
        return "never_lifted"
    return "held_off_target" if row["held"] else "dropped"


def summarise(rows: list[Mapping[str, Any]], seed: int) -> dict[str, Any]:
    """Aggregate per-episode rows (success, final_distance, return) into the report fields; with
    peek_push's events their rates (``peeked``, ``decoy``: :data:`RATE_EVENTS`), and with pick's the
    failed episodes by :func:`pick_failure` (``failures``: counts) and the goals in the air (``in_air``).

    peek_push also gets ``by_peek``: the episodes that peeked and those that did not, each with its
    ``episodes``, ``successes`` and ``decoys``. An actor that uses the flag succeeds on nearly every
    peeked episode, while a blind one splits its on-pad endings between the two pads whether or not it
    peeked; the overall rates cannot tell these apart."""
    n = len(rows)
    k = int(round(sum(r["success"] for r in rows)))
    out: dict[str, Any] = {
        "success_rate": k / n,
        "ci95": list(wilson_interval(k, n)),
        "episodes": n,
        "successes": k,
        "mean_final_distance": float(np.mean([r["final_distance"] for r in rows])),
        "mean_return": float(np.mean([r["return"] for r in rows])),
        "seed": seed,
    }
    for name in RATE_EVENTS:
        if all(name in r for r in rows):
            out[f"{name}_rate"] = float(np.mean([r[name] for r in rows]))
    if all(e in r for e in RATE_EVENTS for r in rows):
        out["by_peek"] = {
            label: {"episodes": len(group), "successes": int(round(sum(r["success"] for r in group))),
                    "decoys": int(round(sum(r["decoy"] for r in group)))}
            for label, group in (("peeked", [r for r in rows if r["peeked"]]),
                                 ("not_peeked", [r for r in rows if not r["peeked"]]))
        }
    if all("goal_height_m" in r for r in rows):
        modes = [pick_failure(r) for r in rows]
        out["failures"] = {m: modes.count(m) for m in PICK_FAILURES}
        in_air = [r["goal_height_m"] >= LIFTED_M for r in rows]
        out["in_air"] = {"episodes": int(sum(in_air)),
                         "successes": int(sum(r["success"] for r, a in zip(rows, in_air) if a))}
    return out


#: Config keys that say how a run was run, not what it learned: runs that differ only in these (and the
#: seed) are seeds of one configuration (:func:`across_seeds`). The time limit is among them because the
#: env steps each run trained for are compared instead: a limit that stopped a run early shows there.
RUN_ONLY_KEYS = frozenset({"seed", "device", "torch_threads", "log_every", "checkpoint_every", "save_replay",
                           "rerun_every", "eval_every", "eval_episodes", "eval_splits", "eval_weights",
                           "eval_split_specs", "time_limit_minutes"})
_MISSING = "<missing>"


def _flat(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, Mapping):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def across_seeds(runs: Mapping[str, Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    """eval.json's runs (name -> ``config``, ``weights``, ``env_steps``, ``splits``) grouped into
    configurations with two or more training seeds: trained runs whose configs agree but for
    :data:`RUN_ONLY_KEYS`, trained for the same env steps and evaluated with the same weights (the expert's
    row and exported policy files stay out; ``init_actor`` / ``init_encoder`` paths must match as written).
    A seed given twice (a copy, or a run and its checkpoint) counts once: the first is kept, the others
    are listed under ``duplicates``.

    Per group, its runs in seed order: ``runs``, ``seeds``, ``env_steps``, ``differs`` (the dotted config
    keys that tell it from the other groups, with its values) and per split ``success_rate`` (the mean over
    seeds), ``ci95`` (95% Student-t interval across seeds: the seed-to-seed spread, which a single run's
    Wilson interval does not show), ``n_seeds``, ``per_seed`` (in ``seeds``' order), ``episodes_per_seed``,
    ``pooled`` (all episodes together: successes, episodes, Wilson interval), ``mean_final_distance``, the
    event rates' means and peek_push's ``by_peek`` summed."""
    keyed: dict[str, list[str]] = {}
    flats: dict[str, dict[str, Any]] = {}
    for name, r in runs.items():
        cfg = r.get("config") or {}
        if not cfg.get("agent") or cfg.get("seed") is None:
            continue  # the expert's row, an exported policy, or a run without a training config
        flats[name] = _flat({k: v for k, v in cfg.items() if k not in RUN_ONLY_KEYS}) | {
            "weights": r.get("weights"), "trained env_steps": r.get("env_steps")}
        keyed.setdefault(repr(sorted(flats[name].items())), []).append(name)
    groups: list[tuple[list[str], list[str]]] = []
    for names in keyed.values():
        by_seed: dict[int, str] = {}
        for n in names:
            by_seed.setdefault(int(runs[n]["config"]["seed"]), n)
        if len(by_seed) >= 2:
            kept = [by_seed[sd] for sd in sorted(by_seed)]
            groups.append((kept, [n for n in names if n not in kept]))
    firsts = [flats[kept[0]] for kept, _ in groups]
    keys = set().union(*firsts) if firsts else set()
    varying = sorted(k for k in keys if len({repr(f.get(k, _MISSING)) for f in firsts}) > 1)
    short = {k: k.rsplit(".", 1)[-1] for k in varying}
    short = {k: v if list(short.values()).count(v) == 1 else k for k, v in short.items()}
    out: dict[str, dict[str, Any]] = {}
    for names, duplicates in groups:
        first = flats[names[0]]
        differs = {k: first.get(k, _MISSING) for k in varying}
        label = ", ".join(f"{short[k]}={v}" for k, v in differs.items()) or f"{names[0]} and its other seeds"
        if label in out:  # configs that differ only where a key is missing in one: keep both, told apart
            label = f"{label} ({names[0]})"
        splits: dict[str, Any] = {}
        for split in sorted({s for n in names for s in runs[n]["splits"]}):
            res = [runs[n]["splits"][split] for n in names if split in runs[n]["splits"]]
            rates = [r["success_rate"] for r in res]
            m, lo, hi = t_interval(rates)
            k, n = sum(r["successes"] for r in res), sum(r["episodes"] for r in res)
            g: dict[str, Any] = {"success_rate": m, "ci95": [lo, hi], "n_seeds": len(res), "per_seed": rates,
                                 "episodes_per_seed": sorted({r["episodes"] for r in res}),
                                 "pooled": {"successes": k, "episodes": n, "ci95": list(wilson_interval(k, n))},
                                 "mean_final_distance": float(np.mean([r["mean_final_distance"] for r in res]))}
            for name in RATE_EVENTS:
                if all(f"{name}_rate" in r for r in res):
                    g[f"{name}_rate"] = float(np.mean([r[f"{name}_rate"] for r in res]))
            if all("by_peek" in r for r in res):
                g["by_peek"] = {lab: {f: sum(r["by_peek"][lab][f] for r in res)
                                      for f in ("episodes", "successes", "decoys")} for lab in ("peeked", "not_peeked")}
            splits[split] = g
        out[label] = {"runs": names, "seeds": [int(runs[n]["config"]["seed"]) for n in names],
                      "env_steps": first["trained env_steps"], "duplicates": duplicates, "differs": differs,
                      "splits": splits}
    return out


def events_line(result: Mapping[str, Any]) -> str:
    """The task events of a :func:`summarise` result as a short text (empty without any)."""
    parts = [f"{name} {result[f'{name}_rate']:.2f}" for name in RATE_EVENTS if f"{name}_rate" in result]
    if "by_peek" in result:
        parts += [f"{label.replace('_', ' ')}: true pad {g['successes']}/{g['episodes']}, decoy "
                  f"{g['decoys']}/{g['episodes']}" for label, g in result["by_peek"].items() if g["episodes"]]
    if "failures" in result:
        f, air = result["failures"], result["in_air"]
        failed = ", ".join(f"{m.replace('_', ' ')} {f[m]}" for m in PICK_FAILURES)
        parts.append(f"failed: {failed}; in-air goals {air['successes']}/{air['episodes']}")
    return "; ".join(parts)
