"""A composed policy's perception module, judged on the policy's own episodes (not a test).

The perception probe (eval/perception_probe.py) measures a module's error on frames of the noisy scripted
expert's episodes, and that error has not predicted how the composed policies do. This measures the module
where its controller takes it: each episode runs the exported policy (``robo_asym.Policy``, as
``robo-asym eval`` does), and at every step the module inside the file (read back with
``robo_asym.deploy.export.perception_from_policy``) estimates the block from the same image and gripper,
against where the block is. Errors are grouped by phase:

- ``far``: the gripper more than 5 cm from the block, the block on the table (the approach);
- ``near``: within 5 cm, the block not lifted (pushing, or closing on it for a grasp);
- ``lifted``: the block more than 2 cm above its resting height (carried: pick-and-place).

Each phase is also split by episodes that succeeded and that failed, and says how far the module put the
block from the gripper against how far it was (``to_gripper_cm``, ``true_to_gripper_cm``): a module that has
learned "the block is at the gripper" from the expert's frames shows an estimate much nearer the gripper
than the block is.

    .venv/bin/python eval/module_on_policy.py POLICY.pt [POLICY.pt ...] [--splits val] [--episodes 50] \
        [--seed 0] [--splits-file F] [--json F]

Env seeds seed, seed+1, ...: the same episodes as ``robo-asym eval POLICY --seed SEED`` on one env.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from robo_asym.io import atomic_write_json, git_revision, machine_info

NEAR_M = 0.05
LIFTED_M = 0.02
PHASES = ("far", "near", "lifted")


def phase_of(block: np.ndarray, gripper: np.ndarray, rest_height: float) -> str:
    """Which phase a step is in (module docstring)."""
    if block[2] - rest_height > LIFTED_M:
        return "lifted"
    return "near" if np.linalg.norm(block - gripper) < NEAR_M else "far"


def _stats(steps: list[tuple[float, float, float]]) -> dict:
    """(error, estimate-to-gripper, block-to-gripper) cm per step -> the phase's figures."""
    if not steps:
        return {"frames": 0}
    e, est, true = np.asarray(steps).T
    return {"frames": int(e.size), "mean_cm": float(e.mean()), "p90_cm": float(np.percentile(e, 90)),
            "to_gripper_cm": float(est.mean()), "true_to_gripper_cm": float(true.mean())}


def run_split(path: str, split: str, episodes: int, seed: int) -> dict:
    """One policy file on one split: success and the module's error per phase, for all, succeeded and failed."""
    import robo_asym
    from robo_asym.deploy.export import perception_from_policy
    from robo_asym.envs import EnvConfig
    from robo_asym.specs import block_position

    policy = robo_asym.Policy.load(path)
    if policy.meta.actor != "modular":
        raise SystemExit(f"module_on_policy: {path} is a {policy.meta.actor!r} policy; a composed one is needed "
                         "(robo-asym export RUN --perception MODULE, or a --percept-module run)")
    module = perception_from_policy(path)
    env = robo_asym.make(EnvConfig.from_dict(policy.meta.env).replace(randomization=split))
    errors: dict[str, dict[str, list]] = {o: {p: [] for p in PHASES} for o in ("succeeded", "failed")}
    successes = 0
    try:
        for ep in range(episodes):
            obs, _ = env.reset(seed=seed + ep)
            policy.reset()
            steps: list[tuple[str, tuple[float, float, float]]] = []
            done, info = False, {}
            while not done:
                grip = obs["proprio"][:3]
                block = block_position(obs["achieved_goal"], obs["state"])
                estimate = module.estimate(obs["image"][None], grip[None])[0]
                pairs = ((estimate, block), (estimate, grip), (block, grip))
                cm = [float(np.linalg.norm(a - b) * 100) for a, b in pairs]
                steps.append((phase_of(block, grip, env.unwrapped.height_offset), tuple(cm)))
                obs, _, terminated, truncated, info = env.step(policy.act(obs["image"], obs["proprio"],
                                                                          obs["desired_goal"]))
                done = terminated or truncated
            won = bool(info.get("is_success", 0.0))
            successes += won
            for phase, err in steps:
                errors["succeeded" if won else "failed"][phase].append(err)
    finally:
        env.close()
    row = {"episodes": episodes, "seed": seed, "success_rate": successes / episodes}
    for phase in PHASES:
        row[phase] = {"all": _stats(errors["succeeded"][phase] + errors["failed"][phase]),
                      **{o: _stats(errors[o][phase]) for o in errors}}
    return row


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("policies", nargs="+", help="composed policy files (robo-asym export ... --perception)")
    p.add_argument("--splits", default="val")
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--splits-file", default=None, help="add the splits of a JSON file (eval/probe_splits.json ...)")
    p.add_argument("--json", default=None, help="default: eval/results/module_on_policy.json")
    args = p.parse_args(argv)
    if args.episodes < 1:
        p.error("--episodes must be >= 1")
    missing = [f for f in args.policies if not Path(f).is_file()]
    if missing:
        p.error(f"no such policy file: {', '.join(missing)}")
    from robo_asym.randomisation import get_split, load_splits

    splits = [s.strip() for s in args.splits.split(",") if s.strip()]
    try:
        if args.splits_file:
            load_splits(args.splits_file)
        for s in splits:
            get_split(s)
    except ValueError as exc:
        p.error(str(exc))
    report = {"benchmark": "module_on_policy", "episodes": args.episodes, "seed": args.seed,
              "near_m": NEAR_M, "lifted_m": LIFTED_M, "policies": {}, "revision": git_revision(),
              "machine": machine_info()}
    print(f"| policy | split | success | {' | '.join(f'{ph} mean / p90 (cm) [frames]' for ph in PHASES)} |")
    print("|---|---|---|" + "---|" * len(PHASES))
    for path in args.policies:
        rows = report["policies"][path] = {}
        for split in splits:
            r = rows[split] = run_split(path, split, args.episodes, args.seed)
            cells = [(f"{r[ph]['all']['mean_cm']:.1f} / {r[ph]['all']['p90_cm']:.1f} [{r[ph]['all']['frames']}]"
                      if r[ph]["all"]["frames"] else "-") for ph in PHASES]
            print(f"| {Path(path).name} | {split} | {r['success_rate']:.2f} | {' | '.join(cells)} |")
    out = atomic_write_json(Path(args.json or "eval/results/module_on_policy.json"), report)
    print(f"wrote {out}")
    return report


if __name__ == "__main__":
    main()
