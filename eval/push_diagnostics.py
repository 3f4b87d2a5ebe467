"""Why pure-RL push is slow on one environment: two diagnostics, printed as tables and written as JSON.

1. ``contact``: how often 50 uniform-random actions move the block (the events HER needs before it
   can relabel anything useful), in our env (splits none and train) and in gymnasium-robotics'
   FetchPush-v4.
2. ``offline``: the oracle learner (TD3 + HER, the push-state preset's agent) trained only on a
   fixed replay of noisy scripted-expert episodes, no environment interaction.  If it learns
   there, the learner is sound and exploration is the bottleneck.

    .venv/bin/python eval/push_diagnostics.py contact --episodes 200 --seed 0
    .venv/bin/python eval/push_diagnostics.py offline --demo-episodes 400 --noise 0.3 --updates 20000 --seed 0

Writes eval/results/push_diag_<mode>.json.
"""

from __future__ import annotations

import argparse
import functools
import sys
import time
from pathlib import Path

import numpy as np

import robo_asym
from robo_asym import specs
from robo_asym.io import atomic_write_json, git_revision, machine_info

RESULTS = Path(__file__).parent / "results"


def moved_fraction(env, episodes: int, seed: int) -> dict[str, float]:
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    moved = []
    for _ in range(episodes):
        obs, _ = env.reset()
        start = obs[specs.ACHIEVED_GOAL].copy()
        for _ in range(50):
            obs, *_ = env.step(rng.uniform(-1, 1, 4).astype(np.float32))
        moved.append(float(np.linalg.norm(obs[specs.ACHIEVED_GOAL] - start)))
    m = np.asarray(moved)
    return {"moved_1cm": float((m > 0.01).mean()), "moved_5cm": float((m > 0.05).mean()), "episodes": episodes}


def contact(args: argparse.Namespace) -> dict:
    sys.path.insert(0, str(Path(__file__).parent))
    from oracle_on_gym_robotics import GymRoboticsAdapter

    envs = {
        f"robo_asym push, split {split}": robo_asym.make(task="push", randomization=split, obs_mode="state",
                                                         seed=args.seed)
        for split in ("none", "train")
    }
    envs["gymnasium-robotics FetchPush-v4"] = GymRoboticsAdapter("push")
    rows = {name: moved_fraction(env, args.episodes, args.seed) for name, env in envs.items()}
    print("| env | random episodes moving the block > 1 cm | > 5 cm |")
    print("|---|---|---|")
    for name, r in rows.items():
        print(f"| {name} | {r['moved_1cm']:.2f} | {r['moved_5cm']:.2f} |")
    return {"rows": rows}


def offline(args: argparse.Namespace) -> dict:
    import torch

    from robo_asym.algorithms.td3 import AsymmetricAgent
    from robo_asym.config import load_preset
    from robo_asym.envs import EnvConfig
    from robo_asym.evaluation import AgentPolicy, evaluate
    from robo_asym.experts import scripted
    from robo_asym.replay import EpisodeReplay, relabel
    from robo_asym.rewards import sparse_goal_reward

    torch.set_num_threads(args.torch_threads)
    cfg = load_preset("push-state")
    spec = specs.obs_spec_for(True, None)
    agent = AsymmetricAgent(cfg.agent, spec, torch.device("cpu"), torch.Generator().manual_seed(args.seed))
    replay = EpisodeReplay(spec, args.demo_episodes * 50, 50)
    rng = np.random.default_rng(args.seed)
    env = robo_asym.make(task="push", randomization="train", obs_mode="state", seed=args.seed)
    successes = []
    for _ in range(args.demo_episodes):
        obs, _ = env.reset()
        expert = scripted("push")
        expert.reset()
        frames = {k: [v] for k, v in obs.items()}
        actions = []
        info: dict = {}
        for _ in range(50):
            a = np.clip(expert.act(obs) + args.noise * rng.standard_normal(4), -1, 1).astype(np.float32)
            obs, _, _, _, info = env.step(a)
            actions.append(a)
            for k, v in obs.items():
                frames[k].append(v)
        successes.append(info["is_success"])
        ep = {"obs": {k: np.stack(v) for k, v in frames.items()}, "action": np.stack(actions)}
        replay.add_episode(ep)
        agent.update_normalizers(ep["obs"])
    reward_fn = functools.partial(sparse_goal_reward, threshold=0.05)
    curve = []
    t0 = time.perf_counter()
    for i in range(1, args.updates + 1):
        batch = relabel(replay.sample(cfg.batch_size, 1, rng), "future", 4, rng, reward_fn)
        agent.update(batch, update_actor=i % agent.policy_delay == 0)
        if i % args.eval_every == 0 or i == args.updates:
            res = evaluate(AgentPolicy(agent), EnvConfig(task="push", obs_mode="state"),
                           episodes=args.eval_episodes, seed=50_000_000 + args.seed)
            curve.append({"updates": i, "success_rate": res["success_rate"], "ci95": res["ci95"],
                          "wall_s": time.perf_counter() - t0})
            print(f"| {i} | {res['success_rate']:.2f} [{res['ci95'][0]:.2f}, {res['ci95'][1]:.2f}] |", flush=True)
    return {"demo_success_rate": float(np.mean(successes)), "demo_episodes": args.demo_episodes,
            "noise": args.noise, "batch_size": cfg.batch_size, "curve": curve}


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("mode", choices=["contact", "offline"])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--episodes", type=int, default=200, help="contact: random episodes per env")
    p.add_argument("--demo-episodes", type=int, default=400)
    p.add_argument("--noise", type=float, default=0.3)
    p.add_argument("--updates", type=int, default=20_000)
    p.add_argument("--eval-every", type=int, default=4_000)
    p.add_argument("--eval-episodes", type=int, default=30)
    p.add_argument("--torch-threads", type=int, default=1)
    args = p.parse_args()
    if args.mode == "offline":
        print("| updates | train success (deterministic policy) |\n|---|---|")
    result = contact(args) if args.mode == "contact" else offline(args)
    result.update({"mode": args.mode, "seed": args.seed, "revision": git_revision(), "machine": machine_info()})
    atomic_write_json(RESULTS / f"push_diag_{args.mode}.json", result)


if __name__ == "__main__":
    main()
