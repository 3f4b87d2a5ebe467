"""Tabular asymmetric A2C on Heaven-Hell with three critics: V(h), V(s), V(h, s) (Baisero & Amato 2022).

The actor is a softmax table over the agent's history features (current observation, remembered priest message),
which determine the belief. Critic kinds, each trained by TD(0) on the same on-policy data:
``history`` V(h) on those features; ``state`` V(s) on the true state; ``history-state`` V(h, s) on both.
The advantage fed to the actor is each critic's TD error. The learned policies are then evaluated exactly
(as finite-state controllers, robo_asym.pomdp). Optimal value: gamma^4 (the priest detour); a gamble: 0.
Every ``--curve-every`` episodes the current policy's V(h0) is evaluated exactly too (it draws nothing
from the run's generator, so the runs are the same with or without it): the learning curves, mean and
95% t-interval over the seeds per critic, go to the JSON and to a PNG beside it.

    .venv/bin/python eval/pomdp_bench.py [--episodes 3000] [--seeds 0,1,2] [--curve-every 100] \
        [--json eval/results/pomdp_bench.json]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from robo_asym import pomdp as P
from robo_asym.evaluation.core import t_interval
from robo_asym.evaluation.report import mean_band_chart
from robo_asym.io import atomic_write_json, git_revision, machine_info

CRITICS = ("history", "state", "history-state")
LABELS = {"history": "history critic V(h)", "state": "state critic V(s)",
          "history-state": "history-state critic V(h, s)"}
MEMORY = ("none", "left", "right")


def _memory(m: int, obs_name: str) -> int:
    return MEMORY.index(obs_name[2:]) if obs_name.startswith("P:") else m


def _softmax(x: np.ndarray) -> np.ndarray:
    z = np.exp(x - x.max())
    return z / z.sum()


def train(hh: P.POMDP, critic: str, episodes: int, rng: np.random.Generator, lr_pi: float = 0.3,
          lr_v: float = 0.3, max_steps: int = 30, curve_every: int = 0) -> tuple[np.ndarray, list[tuple[int, float]]]:
    """One run; returns the actor's logits theta[obs, memory, action] and, every ``curve_every`` episodes
    (0: never), the exact V(h0) of the policy so far, as (episodes trained, V(h0)) from episode 0."""
    n_o, n_s = hh.n_obs, hh.n_states
    theta = np.zeros((n_o, len(MEMORY), hh.n_actions))
    tables = {"history": np.zeros((n_o, len(MEMORY))), "state": np.zeros(n_s),
              "history-state": np.zeros((n_o, len(MEMORY), n_s))}
    v = tables[critic]
    key = {"history": lambda o, m, s: (o, m), "state": lambda o, m, s: s,
           "history-state": lambda o, m, s: (o, m, s)}[critic]
    done, start_obs = hh.states.index("done"), hh.observations.index("S")
    curve = []
    for episode in range(episodes):
        if curve_every and episode % curve_every == 0:
            curve.append((episode, P.evaluate_history(hh, policy_fsc(hh, theta)).v_h))
        s, o, m = int(rng.choice(n_s, p=hh.b0)), start_obs, 0
        for _t in range(max_steps):
            pi = _softmax(theta[o, m])
            a = int(rng.choice(hh.n_actions, p=pi))
            s2, o2, r = hh.sample(rng, s, a)
            m2 = _memory(m, hh.observations[o2])
            target = r + (0.0 if s2 == done else hh.gamma * v[key(o2, m2, s2)])
            delta = target - v[key(o, m, s)]
            v[key(o, m, s)] += lr_v * delta
            grad = -pi
            grad[a] += 1.0
            theta[o, m] += lr_pi * delta * grad
            s, o, m = s2, o2, m2
            if s == done:
                break
    if curve_every:
        curve.append((episodes, P.evaluate_history(hh, policy_fsc(hh, theta)).v_h))
    return theta, curve


def policy_fsc(hh: P.POMDP, theta: np.ndarray) -> P.FSC:
    """The tabular policy as an FSC with nodes (last observation, memory)."""
    n_o = hh.n_obs
    nodes = [(o, m) for o in range(n_o) for m in range(len(MEMORY))]
    psi = np.array([_softmax(theta[o, m]) for o, m in nodes])
    eta = np.zeros((len(nodes), n_o, len(nodes)))
    for i, (_, m) in enumerate(nodes):
        for o2 in range(n_o):
            eta[i, o2, nodes.index((o2, _memory(m, hh.observations[o2])))] = 1.0
    names = tuple(f"{hh.observations[o]}/{MEMORY[m]}" for o, m in nodes)
    return P.FSC(psi, eta, nodes.index((hh.observations.index("S"), 0)), names)


def greedy_path(hh: P.POMDP, theta: np.ndarray, side: str, max_steps: int = 12) -> str:
    """The greedy policy's actions from the start when heaven is on ``side`` (deterministic environment)."""
    s, o, m, acts = hh.states.index(f"S|heaven-{side}"), hh.observations.index("S"), 0, []
    for _ in range(max_steps):
        a = int(np.argmax(theta[o, m]))
        acts.append(hh.actions[a][0].upper())
        r = hh.R[s, a]
        s = int(np.argmax(hh.T[a, s]))
        o = int(np.argmax(hh.O[a, s]))
        m = _memory(m, hh.observations[o])
        if hh.states[s] == "done":
            return "".join(acts) + ("+" if r > 0 else "-")
    return "".join(acts) + "..."


def classify(path_left: str, path_right: str) -> str:
    if path_left.endswith("+") and path_right.endswith("+"):
        return "priest" if path_left.startswith("L") else "other"
    if path_left.endswith("...") or path_right.endswith("..."):
        return "wanders"
    return "gambles"


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--episodes", type=int, default=3000)
    p.add_argument("--seeds", default="0,1,2")
    p.add_argument("--curve-every", type=int, default=100, help="episodes between exact evaluations (0: none)")
    p.add_argument("--json", default="eval/results/pomdp_bench.json")
    args = p.parse_args()
    if args.episodes < 1 or args.curve_every < 0:
        p.error("--episodes must be >= 1 and --curve-every >= 0")
    hh = P.heaven_hell(gamma=0.9)
    seeds = [int(x) for x in args.seeds.split(",") if x.strip()]
    t0, rows = time.time(), []
    print(f"Heaven-Hell, gamma {hh.gamma}: optimal V(h0) = {hh.gamma ** 4:.4f} (priest), gamble = 0")
    print(f"{'critic':>14} {'seed':>4} {'V(h0) exact':>11} {'P(left@start)':>13} {'greedy (L|R heaven)':>22} "
          f"{'kind':>8}")
    curves: dict[str, list[list[tuple[int, float]]]] = {c: [] for c in CRITICS}
    for critic in CRITICS:
        for seed in seeds:
            theta, curve = train(hh, critic, args.episodes, np.random.default_rng(seed), curve_every=args.curve_every)
            curves[critic].append(curve)
            fsc = policy_fsc(hh, theta)
            v0 = P.evaluate_history(hh, fsc).v_h
            p_left = float(fsc.psi[fsc.n0, hh.actions.index("left")])
            pl, pr = greedy_path(hh, theta, "left"), greedy_path(hh, theta, "right")
            kind = classify(pl, pr)
            rows.append(dict(critic=critic, seed=seed, v_h0=v0, p_left_at_start=p_left, greedy_heaven_left=pl,
                             greedy_heaven_right=pr, kind=kind))
            print(f"{critic:>14} {seed:>4} {v0:>11.4f} {p_left:>13.3f} {pl + ' | ' + pr:>22} {kind:>8}")
    elapsed = time.time() - t0
    print(f"({elapsed:.1f} s; greedy paths: U/D/L/R actions, + heaven, - hell, ... no end in 12 steps)")
    bands = {c: [(runs[0][i][0], *t_interval([r[i][1] for r in runs], bounds=None)) for i in range(len(runs[0]))]
             for c, runs in curves.items() if runs and runs[0]}
    if bands:
        marks = [x for x, *_ in next(iter(bands.values()))]
        shown = sorted({marks[(len(marks) - 1) * k // 4] for k in range(5)})  # five columns, first to last
        print(f"V(h0) during training, mean [95% t-interval] over {len(seeds)} seeds:")
        print("| critic | " + " | ".join(f"{x} episodes" for x in shown) + " |")
        print("|---|" + "---|" * len(shown))
        for c, pts in bands.items():
            cells = [f"{m:.3f} [{lo:.3f}, {hi:.3f}]" for x, m, lo, hi in pts if x in shown]
            print(f"| {LABELS[c]} | " + " | ".join(cells) + " |")
        png = Path(args.json).with_suffix(".png")
        # history and history-state learn alike: the one drawn last is dashed, so that both show
        mean_band_chart([{"label": LABELS[c], "points": pts, "style": "--" if c == "history-state" else "-"}
                         for c, pts in bands.items()], png,
                        f"Heaven-Hell, tabular asymmetric A2C: exact V(h0) of the policy, mean over seeds "
                        f"{seeds}\nshaded: 95% t-interval", "training episodes", "V(h0) (exact)",
                        reference=(hh.gamma ** 4, f"optimum {hh.gamma ** 4:.4f} (the priest detour)"))
        print(f"wrote {png}")
    atomic_write_json(args.json, dict(benchmark="pomdp_bench", task="heaven-hell", gamma=hh.gamma,
                                      episodes=args.episodes, seeds=seeds, revision=git_revision(),
                                      machine=machine_info(), seconds=elapsed, optimal_v_h0=hh.gamma ** 4,
                                      rows=rows, curve_every=args.curve_every,
                                      curves={c: [dict(episodes=x, mean=m, lo=lo, hi=hi) for x, m, lo, hi in pts]
                                              for c, pts in bands.items()},
                                      curves_per_seed={c: [[list(pt) for pt in run] for run in runs]
                                                       for c, runs in curves.items()}))


if __name__ == "__main__":
    main()
