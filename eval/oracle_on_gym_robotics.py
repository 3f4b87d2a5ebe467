"""Diagnostic: train our oracle (state actor) learner on gymnasium-robotics' own Fetch env.

Separates learner problems from environment differences: the same Trainer, agent, replay and
HER run on ``FetchPush-v4`` (or Reach / PickAndPlace) through a thin adapter that gives the
gymnasium-robotics observation our keys (``state`` = its 25-d ``observation``, ``proprio`` taken
from it, both goals).  The final evaluation runs the deterministic policy on the same adapter.

    .venv/bin/python eval/oracle_on_gym_robotics.py --task push --total-steps 100000 --seed 0 \
        --out runs/diag/gymrob-push [--set agent.algo=ddpg ...]

Not a test: it prints a table and writes RUN/benchmark.json and eval/results/<name>.json.
Needs mujoco < 3.12 (gymnasium-robotics 1.4.2; ``make setup`` installs 3.11): on newer MuJoCo it
refuses in one line before training.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from robo_asym import specs
from robo_asym.bench.gym_robotics_rate import unsupported_reason
from robo_asym.config import load_preset
from robo_asym.evaluation import AgentPolicy, evaluate
from robo_asym.io import atomic_write_json, git_revision, machine_info

GYM_IDS = {"reach": "FetchReach-v4", "push": "FetchPush-v4", "pick_and_place": "FetchPickAndPlace-v4"}


class GymRoboticsAdapter:
    """gymnasium-robotics Fetch env with robo_asym's observation keys (state observations only).

    gymnasium-robotics' 25-d observation (object tasks) is grip_pos(3), object_pos(3),
    object_rel_pos(3), gripper_state(2), object_rot(3), object_velp(3), object_velr(3),
    grip_velp(3), gripper_vel(2): the same layout as our ``state``.  Reach's is 10-d
    (grip_pos, gripper_state, grip_velp, gripper_vel), also ours.
    """

    def __init__(self, task: str, **_: Any) -> None:
        import gymnasium as gym
        import gymnasium_robotics

        from robo_asym.envs.tasks import get_task

        gym.register_envs(gymnasium_robotics)
        self.task = get_task(task)
        self._env = gym.make(GYM_IDS[task]).unwrapped  # no TimeLimit: the loop counts steps
        self.obs_spec = specs.obs_spec_for(self.task.has_object, None)
        self.np_random = np.random.default_rng(0)
        self._steps = 0

    def _obs(self, o: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        x = o["observation"].astype(np.float32)
        if self.task.has_object:
            proprio = np.concatenate([x[0:3], x[20:23], x[9:11], x[23:25]])
        else:
            proprio = np.concatenate([x[0:3], x[5:8], x[3:5], x[8:10]])
        return {
            specs.PROPRIO: proprio.astype(np.float32),
            specs.DESIRED_GOAL: o["desired_goal"].astype(np.float32),
            specs.ACHIEVED_GOAL: o["achieved_goal"].astype(np.float32),
            specs.STATE: x,
        }

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self.np_random = np.random.default_rng(seed)
        o, _ = self._env.reset(seed=int(self.np_random.integers(0, 2**31 - 1)))
        self._steps = 0
        obs = self._obs(o)
        return obs, {"is_success": float(self._env._is_success(o["achieved_goal"], o["desired_goal"])), "domain": {}}

    def step(self, action):
        o, r, term, _, info = self._env.step(np.asarray(action, dtype=np.float32))
        self._steps += 1
        trunc = self._steps >= self.task.max_episode_steps
        return self._obs(o), float(r), bool(term), trunc, {"is_success": float(info["is_success"]), "domain": {}}

    def close(self) -> None:
        self._env.close()


def parse_overrides(items: list[str]) -> tuple[dict[str, Any], dict[str, Any]]:
    top: dict[str, Any] = {}
    agent: dict[str, Any] = {}
    for item in items:
        key, _, raw = item.partition("=")
        if not raw:
            raise SystemExit(f"--set expects KEY=VALUE (agent fields as agent.NAME), got {item!r}")
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        if key.startswith("agent."):
            agent[key[len("agent."):]] = value
        else:
            top[key] = value
    return top, agent


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--task", default="push", choices=sorted(GYM_IDS))
    p.add_argument("--preset", default="push-state")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--total-steps", type=int, default=100_000)
    p.add_argument("--final-episodes", type=int, default=50)
    p.add_argument("--set", nargs="*", default=[], help="overrides KEY=VALUE; agent fields as agent.NAME")
    p.add_argument("--out", required=True)
    args = p.parse_args()
    why = unsupported_reason()  # before any training: gymnasium-robotics 1.4.2 breaks on mujoco >= 3.12
    if why is not None:
        raise SystemExit(f"oracle_on_gym_robotics: {why}")

    import robo_asym.train.collect as collect
    from robo_asym.train.loop import Trainer, read_metrics

    top, agent_over = parse_overrides(args.set)
    cfg = load_preset(args.preset)
    cfg = dataclasses.replace(
        cfg, env=cfg.env.replace(task=args.task), seed=args.seed, total_steps=args.total_steps, num_envs=1,
        eval_every=0, torch_threads=1, **top,
        agent=dataclasses.replace(cfg.agent, **agent_over),
    )
    collect._make_env = lambda config: GymRoboticsAdapter(config.task)  # the diagnostic's only change
    t0 = time.perf_counter()
    trainer = Trainer(cfg, args.out, overwrite=True)
    trainer.evaluate = lambda: {}  # our evaluator runs our env; evaluate on the adapter below
    trainer.run()
    wall = time.perf_counter() - t0
    final = evaluate(AgentPolicy(trainer.agent), cfg.eval_env("none"), episodes=args.final_episodes,
                     seed=50_000_000 + args.seed, make_env=lambda: GymRoboticsAdapter(args.task))
    rows = read_metrics(args.out)
    curve = [(r["env_steps"], r.get("rollout/success_rate")) for r in rows]
    result = {
        "env": GYM_IDS[args.task], "preset": args.preset, "overrides": args.set, "seed": args.seed,
        "env_steps": trainer.env_steps, "updates": trainer.agent.num_updates, "wall_s": wall,
        "final": final, "training_success_curve": curve,
        "revision": git_revision(), "machine": machine_info(), "config": cfg.to_dict(),
    }
    atomic_write_json(Path(args.out) / "benchmark.json", result)
    name = Path(args.out).name
    atomic_write_json(Path(__file__).parent / "results" / f"gymrob_{name}.json", result)
    print(f"| env | steps | updates | wall min | final success ({args.final_episodes} ep) | final dist |")
    print(f"| {GYM_IDS[args.task]} | {trainer.env_steps} | {trainer.agent.num_updates} | {wall / 60:.1f} | "
          f"{final['success_rate']:.2f} | {final['mean_final_distance']:.3f} |")


if __name__ == "__main__":
    main()
