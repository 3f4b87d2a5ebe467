"""How accurately must a pixel policy read the block? A perfect-perception run under perception error (not a test).

A ``recurrent-percept`` actor (``obs_mode="percept"``: it reads the block's position) is rolled out
with an error on that position (EnvConfig ``percept_bias_cm``: a fixed offset per episode in a random
direction in the table plane, what a shifted camera or a biased detector gives; ``percept_noise_cm``:
fresh Gaussian noise per step and axis). Each row is one error level on the same env seeds, so the
table says how fast success falls with the error a perception module would make, in the cm that
eval/perception_probe.py and eval/policy_probe.py report. A run trained with an error of its own is
evaluated at each level instead of it.

    .venv/bin/python eval/percept_noise.py runs/bench/push-percept-s0 [--split train] [--episodes 50] \
        [--bias 0,1,2,3,5] [--noise 1,2,3,5] [--both 2:2] [--seed 0] [--json F]

The errors come from each episode's seeded domain stream: the same command gives the same table.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from robo_asym.io import atomic_write_json, git_revision, machine_info


def _levels(text: str, name: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise SystemExit(f"--{name} must be comma-separated numbers of cm, got {text!r}") from None
    if any(not (math.isfinite(v) and v >= 0) for v in values):
        raise SystemExit(f"--{name} needs finite values >= 0 (cm), got {text!r}")
    return values


def _pairs(text: str) -> list[tuple[float, float]]:
    """``--both "2:2,3:1"`` -> [(2, 2), (3, 1)]: rows with a bias and a noise together."""
    out = []
    for item in (t.strip() for t in text.split(",") if t.strip()):
        bias, sep, noise = item.partition(":")
        if not sep:
            raise SystemExit(f"--both takes BIAS:NOISE pairs in cm, e.g. 2:2,3:1; got {item!r}")
        values = _levels(bias, "both") + _levels(noise, "both")
        if len(values) != 2:
            raise SystemExit(f"--both takes BIAS:NOISE pairs in cm, e.g. 2:2,3:1; got {item!r}")
        out.append((values[0], values[1]))
    return out


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("run", help="a run directory or checkpoint of a recurrent-percept actor")
    p.add_argument("--split", default="train", help="randomisation split (percept mode: looks change nothing)")
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--bias", default="0,1,2,3,5", help="per-episode offsets to try, cm (noise 0)")
    p.add_argument("--noise", default="1,2,3,5", help="per-step Gaussian sigmas to try, cm (bias 0)")
    p.add_argument("--both", default="", help="BIAS:NOISE pairs in cm, rows with both errors at once")
    p.add_argument("--seed", type=int, default=0, help="first env seed (episode i: seed + i)")
    p.add_argument("--weights", default=None, choices=("online", "target"), help="default: the run's eval_weights")
    p.add_argument("--json", default=None, help="default: RUN/percept_noise.json")
    args = p.parse_args(argv)
    if args.episodes < 1:
        p.error("--episodes must be >= 1")
    rows_spec = ([(b, 0.0) for b in _levels(args.bias, "bias")] + [(0.0, s) for s in _levels(args.noise, "noise")]
                 + _pairs(args.both))
    if not rows_spec:
        p.error("no error levels: give --bias, --noise or --both")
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
    weights = args.weights or cfg.eval_weights
    trained = {k: getattr(cfg.env, k) for k in ("percept_bias_cm", "percept_noise_cm")}
    rows = []
    how = (f"trained on the estimates of the perception module {cfg.percept_module} (these rows replace them "
           "with the simulator's block plus synthetic errors)" if cfg.percept_module else
           f"trained with bias {trained['percept_bias_cm']:g} cm, noise {trained['percept_noise_cm']:g} cm")
    print(f"{args.run}: {args.episodes} episodes per row, split {args.split}, env seeds {args.seed}-"
          f"{args.seed + args.episodes - 1}, {weights} actor; {how}")
    print(f"{'bias (cm)':>9}  {'noise (cm)':>10}  {'success [95% CI]':<22}  final distance (m)")
    for bias, noise in rows_spec:
        env = cfg.env.replace(randomization=args.split, percept_bias_cm=bias, percept_noise_cm=noise)
        r = evaluate(AgentPolicy(agent, weights), env, episodes=args.episodes, seed=args.seed)
        lo, hi = r["ci95"]
        rows.append({"bias_cm": bias, "noise_cm": noise, "success_rate": r["success_rate"],
                     "success_ci95": [lo, hi], "mean_final_distance": r["mean_final_distance"]})
        print(f"{bias:>9g}  {noise:>10g}  {r['success_rate']:.2f} [{lo:.2f}, {hi:.2f}]{'':8}  "
              f"{r['mean_final_distance']:.3f}")
    run = Path(args.run)
    path = Path(args.json) if args.json else (run if run.is_dir() else run.parent) / "percept_noise.json"
    report = {"benchmark": "percept_noise", "run": str(args.run), "env_steps": ckpt.get("env_steps"),
              "trained_with": trained, "split": args.split, "episodes": args.episodes, "seed": args.seed,
              "weights": weights,
              "rows": rows, "revision": git_revision(), "machine": machine_info()}
    atomic_write_json(path, report)
    print(f"wrote {path}")
    return report


if __name__ == "__main__":
    main()
