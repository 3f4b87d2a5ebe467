"""How accurately must a pixel policy read the block? A perfect-perception run under perception error (not a test).

A ``recurrent-percept`` actor (``obs_mode="percept"``: it reads the block's exact position) is rolled
out with an error added to that position before it acts: a fixed offset per episode (``bias``: what a
shifted camera or a mis-calibrated detector gives; uniform direction in the table plane) and fresh
noise at every step (``noise``: isotropic Gaussian, per axis). Each row is one error level on the same
env seeds, so the table says how fast success falls with the error a perception module would make,
in the cm that eval/perception_probe.py and eval/policy_probe.py report.

    .venv/bin/python eval/percept_noise.py runs/bench/push-percept-s0 [--split train] [--episodes 50] \
        [--bias 0,1,2,3,5] [--noise 0,1,2,3,5] [--seed 0] [--json F]

Errors are drawn from a generator seeded by ``--seed``: the same command gives the same table.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from robo_asym.io import atomic_write_json, git_revision, machine_info


class PerceptError:
    """An evaluation policy whose ``obs['percept']`` block position gets ``bias_cm`` (per episode, in the
    table plane) plus ``noise_cm`` (per step and axis, Gaussian) of error before the wrapped policy acts."""

    def __init__(self, policy, bias_cm: float, noise_cm: float, rng: np.random.Generator) -> None:
        self.policy, self.bias, self.noise, self.rng = policy, bias_cm / 100, noise_cm / 100, rng
        self.offset = np.zeros(3)

    def reset(self, batch_size: int) -> None:
        if batch_size != 1:
            raise ValueError("PerceptError runs one episode at a time")
        angle = self.rng.uniform(0, 2 * np.pi)
        self.offset = self.bias * np.array([np.cos(angle), np.sin(angle), 0.0])
        self.policy.reset(batch_size)

    def act(self, obs: Mapping[str, np.ndarray], first: np.ndarray) -> np.ndarray:
        percept = obs["percept"].copy()
        err = self.offset + (self.rng.normal(0.0, self.noise, 3) if self.noise > 0 else 0.0)
        percept[..., :3] += err.astype(np.float32)
        return self.policy.act({**obs, "percept": percept}, first)


def _levels(text: str, name: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise SystemExit(f"--{name} must be comma-separated numbers of cm, got {text!r}") from None
    if not values or min(values) < 0:
        raise SystemExit(f"--{name} needs one or more values >= 0 (cm), got {text!r}")
    return values


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("run", help="a run directory or checkpoint of a recurrent-percept actor")
    p.add_argument("--split", default="train", help="randomisation split (percept mode: looks change nothing)")
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--bias", default="0,1,2,3,5", help="per-episode offsets to try, cm (noise 0)")
    p.add_argument("--noise", default="1,2,3,5", help="per-step Gaussian sigmas to try, cm (bias 0)")
    p.add_argument("--seed", type=int, default=0, help="first env seed, and the error generator's seed")
    p.add_argument("--weights", default="target", choices=("online", "target"))
    p.add_argument("--json", default=None, help="default: RUN/percept_noise.json")
    args = p.parse_args(argv)
    if args.episodes < 1:
        p.error("--episodes must be >= 1")
    rows_spec = [(b, 0.0) for b in _levels(args.bias, "bias")] + [(0.0, s) for s in _levels(args.noise, "noise")]
    from robo_asym.deploy.export import load_agent
    from robo_asym.evaluation.core import AgentPolicy, evaluate
    from robo_asym.randomisation import get_split

    try:
        get_split(args.split)
        agent, cfg, ckpt = load_agent(args.run)
    except (ValueError, FileNotFoundError) as exc:
        p.error(str(exc))
    if not agent.policy.actor.reads_percept:
        p.error(f"{args.run}: actor {cfg.agent.actor!r} does not read obs['percept']; "
                "train one with a *-percept preset")
    env = cfg.env.replace(randomization=args.split)
    rows = []
    print(f"{args.run}: {args.episodes} episodes per row, split {args.split}, env seeds {args.seed}-"
          f"{args.seed + args.episodes - 1}, {args.weights} actor")
    print(f"{'bias (cm)':>9}  {'noise (cm)':>10}  {'success [95% CI]':<22}  final distance (m)")
    for bias, noise in rows_spec:
        policy = PerceptError(AgentPolicy(agent, args.weights), bias, noise, np.random.default_rng(args.seed))
        r = evaluate(policy, env, episodes=args.episodes, seed=args.seed)
        lo, hi = r["ci95"]
        rows.append({"bias_cm": bias, "noise_cm": noise, "success_rate": r["success_rate"],
                     "success_ci95": [lo, hi], "mean_final_distance": r["mean_final_distance"]})
        print(f"{bias:>9g}  {noise:>10g}  {r['success_rate']:.2f} [{lo:.2f}, {hi:.2f}]{'':8}  "
              f"{r['mean_final_distance']:.3f}")
    run = Path(args.run)
    path = Path(args.json) if args.json else (run if run.is_dir() else run.parent) / "percept_noise.json"
    report = {"benchmark": "percept_noise", "run": str(args.run), "env_steps": ckpt.get("env_steps"),
              "split": args.split, "episodes": args.episodes, "seed": args.seed, "weights": args.weights,
              "rows": rows, "revision": git_revision(), "machine": machine_info()}
    atomic_write_json(path, report)
    print(f"wrote {path}")
    return report


if __name__ == "__main__":
    main()
