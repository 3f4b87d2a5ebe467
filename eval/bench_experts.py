"""Scripted-expert success over 100 episodes per task and split (targets: >= 95% train, >= 90% heldout;
>= 95% everywhere for peek_push).

    .venv/bin/python eval/bench_experts.py [--episodes 100] [--json eval/results/experts.json]
"""

from __future__ import annotations

import argparse
import time

import robo_asym  # noqa: F401  (GL backend first)
from robo_asym.envs import EnvConfig
from robo_asym.evaluation import ExpertPolicy, evaluate
from robo_asym.io import atomic_write_json, git_revision, machine_info


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=1000)
    p.add_argument("--json", default="eval/results/experts.json")
    p.add_argument("--splits", default="none,train,val,heldout,heldout-photo", help="comma-separated splits")
    p.add_argument("--tasks", default="reach,push,peek_push,pick_and_place", help="comma-separated tasks")
    args = p.parse_args()
    rows = {}
    print(f"{'task':>16} {'split':>13} {'success':>8} {'95% CI':>16} {'final dist':>10}")
    t0 = time.time()
    for task in [t.strip() for t in args.tasks.split(",") if t.strip()]:
        for split in [s.strip() for s in args.splits.split(",") if s.strip()]:
            r = evaluate(ExpertPolicy(task), EnvConfig(task=task, randomization=split, obs_mode="state"),
                         episodes=args.episodes, seed=args.seed)
            rows[f"{task}/{split}"] = r
            print(f"{task:>16} {split:>13} {r['success_rate']:>8.2f} [{r['ci95'][0]:.2f}, {r['ci95'][1]:.2f}]"
                  f" {r['mean_final_distance']:>10.3f}")
    atomic_write_json(args.json, {"benchmark": "experts", "episodes": args.episodes, "seed": args.seed,
                                  "revision": git_revision(), "machine": machine_info(), "results": rows,
                                  "seconds": time.time() - t0})
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
