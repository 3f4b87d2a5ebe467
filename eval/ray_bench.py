"""Ray scale-out on this machine (not a test): evaluation episodes/s with K Ray workers against the
serial backend (and the identical figures), training collection env steps/s with
``--collector ray`` against the in-process collector, and each Ray worker's resident memory.
``--profile N`` adds where the time goes: N episodes per worker on the Ray workers (worker i takes env
seeds 1 + iN onwards) and N episodes (the first worker's seeds) through the same worker code in this
process, each split into env steps (physics and
rendering), resets, the policy's forward and the rest, with each process's CPU seconds and thread settings.

    .venv/bin/python eval/ray_bench.py runs/bench/reach-pixels-s0 --episodes 20 --workers 2 \\
        --json eval/results/ray_bench.json [--profile 20]

Run it alone on the machine: anything beside it changes every figure.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")


def _rss_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def _eval(run: str, episodes: int, out: Path, extra: list[str]) -> tuple[float, dict[str, Any]]:
    from robo_asym.evaluation.cli import build_parser, execute, validate

    plan = validate(build_parser().parse_args([run, "--splits", "train", "--episodes", str(episodes), "--seed", "0",
                                               "--out", str(out), *extra]))
    t0 = time.perf_counter()
    execute(plan)
    wall = time.perf_counter() - t0
    return wall, json.loads((out / "eval.json").read_text())["runs"]


def eval_bench(run: str, episodes: int, workers: int, tmp: Path) -> dict[str, Any]:
    from robo_asym.distributed.evaluation import RayEvaluator
    from robo_asym.distributed.session import ray_session

    serial_s, serial = _eval(run, episodes, tmp / "serial", [])
    t0 = time.perf_counter()
    with ray_session(None, num_cpus=workers):
        start_s = time.perf_counter() - t0
        ray_s, on_ray = _eval(run, episodes, tmp / "ray", ["--backend", "ray", "--num-workers", str(workers)])
        # the same workers again, for their memory with the policy loaded and one episode rendered
        from robo_asym.evaluation.cli import build_parser, validate

        entry = validate(build_parser().parse_args([run, "--out", str(tmp / "probe")])).entries[0]
        probe = RayEvaluator(workers)
        rows = probe.episodes(entry.name, entry.target, entry.expert, entry.env.replace(randomization="train"),
                              workers, 0)
        pids = probe.pids()  # the workers that just ran those episodes
        rss = [_rss_mib(p) for p in pids]
        probe.close()
        assert len(rows) == workers
    return {"episodes": episodes, "workers": workers, "serial_s": serial_s, "ray_s": ray_s, "ray_start_s": start_s,
            "serial_episodes_per_s": episodes / serial_s, "ray_episodes_per_s": episodes / ray_s,
            "speedup": serial_s / ray_s, "identical": serial == on_ray, "worker_rss_mib": rss,
            "success": {k: v["splits"]["train"]["success_rate"] for k, v in serial.items()}}


def _delta(after: dict[str, Any], before: dict[str, Any]) -> dict[str, Any]:
    keys = ("busy_s", "env_step_s", "env_reset_s", "policy_s", "episodes", "cpu_s")
    return {**{k: after[k] - before[k] for k in keys}, "torch_threads": after["torch_threads"], "env": after["env"]}


def _per_episode_ms(d: dict[str, Any]) -> dict[str, Any]:
    n = max(d["episodes"], 1)
    keys = ("busy_s", "env_step_s", "env_reset_s", "policy_s", "cpu_s")
    out = {k[:-2] + "_ms": 1000 * d[k] / n for k in keys}
    out["other_ms"] = out["busy_ms"] - out["env_step_ms"] - out["env_reset_ms"] - out["policy_ms"]
    return {**out, "episodes": d["episodes"], "torch_threads": d["torch_threads"], "env": d["env"]}


def profile_bench(run: str, episodes: int, workers: int, tmp: Path) -> dict[str, Any]:
    """``episodes`` episodes per worker on ``workers`` Ray workers, and the same worker code in this process."""
    from robo_asym.distributed.evaluation import RayEvaluator, _EvalWorker
    from robo_asym.distributed.session import ray_session
    from robo_asym.evaluation.cli import build_parser, validate

    entry = validate(build_parser().parse_args([run, "--out", str(tmp / "profile")])).entries[0]
    env = entry.env.replace(randomization="train")
    local = _EvalWorker(entry.target, entry.expert)
    local.episodes(env, 0, 0, 1)  # warm: model, renderer, policy
    before = local.stats()
    t0 = time.perf_counter()
    local.episodes(env, 0, 1, episodes)
    serial = {"wall_s": time.perf_counter() - t0, "worker": _per_episode_ms(_delta(local.stats(), before))}
    local.close()  # its renderer's GL context, before the Ray workers make theirs
    with ray_session(None, num_cpus=workers) as ray:
        ev = RayEvaluator(workers)
        actors = ev.actors(entry.name, entry.target, entry.expert)
        ray.get([a.episodes.remote(env, 0, 0, 1) for a in actors])  # warm, as above
        before = ray.get([a.stats.remote() for a in actors])
        t0 = time.perf_counter()
        ray.get([a.episodes.remote(env, 0, 1 + i * episodes, episodes) for i, a in enumerate(actors)])
        wall = time.perf_counter() - t0
        after = ray.get([a.stats.remote() for a in actors])
        ev.close()
    per = [_per_episode_ms(_delta(a, b)) for a, b in zip(after, before)]
    return {"episodes_per_worker": episodes, "workers": workers, "serial": serial,
            "ray": {"wall_s": wall, "workers": per,
                    "busy_fraction": [p["busy_ms"] * episodes / 1000 / wall for p in per]},
            "speedup": serial["wall_s"] * workers / wall}


def collect_bench(steps: int, workers: int, tmp: Path) -> dict[str, Any]:
    from robo_asym.config import load_preset
    from robo_asym.train.loop import Trainer

    base = load_preset("reach-pixels")
    base = dataclasses.replace(base, total_steps=steps, warmup_steps=0, demo_episodes=0, eval_every=0,
                               eval_episodes=1, checkpoint_every=0, rerun_every=0, updates_per_step=0.01,
                               agent=dataclasses.replace(base.agent, bc_weight=0.0))
    rows = {}
    for name, cfg in (("in-process, 1 env", dataclasses.replace(base, num_envs=1)),
                      (f"AsyncVectorEnv, {workers} envs", dataclasses.replace(base, num_envs=workers)),
                      (f"ray, {workers} workers", dataclasses.replace(base, num_envs=workers, collector="ray"))):
        trainer = Trainer(cfg, tmp / name.replace(" ", "_").replace(",", ""), progress=False)
        rss = None
        if cfg.collector == "ray":
            rss = [_rss_mib(p) for p in trainer.pool.ray.get([a.pid.remote() for a in trainer.pool.actors])]
        t0 = time.perf_counter()
        summary = trainer.run()
        wall = time.perf_counter() - t0
        rows[name] = {"env_steps": summary["env_steps"], "updates": summary["updates"], "wall_s": wall,
                      "env_steps_per_s": summary["charts/sps"], "worker_rss_mib": rss,
                      "weight_lag_updates": summary.get("collect/weight_lag_updates")}
    return {"steps": steps, "updates_per_step": 0.01, "preset": "reach-pixels (84x84, actor acting from step 0)",
            "rows": rows}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run", help="a trained run to evaluate (e.g. runs/bench/reach-pixels-s0)")
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--collect-steps", type=int, default=1500)
    p.add_argument("--json", default=None)
    p.add_argument("--profile", type=int, default=0, metavar="N",
                   help="also time N episodes per worker, split by where the time goes (0: skip)")
    args = p.parse_args()
    for flag, value, least in (("--episodes", args.episodes, 1), ("--workers", args.workers, 1),
                               ("--collect-steps", args.collect_steps, 1), ("--profile", args.profile, 0)):
        if value < least:
            p.error(f"{flag} must be >= {least}, got {value}")

    from robo_asym.io import atomic_write_json, git_revision, machine_info

    with tempfile.TemporaryDirectory() as tmp:
        ev = eval_bench(args.run, args.episodes, args.workers, Path(tmp))
        col = collect_bench(args.collect_steps, args.workers, Path(tmp))
        prof = profile_bench(args.run, args.profile, args.workers, Path(tmp)) if args.profile else None
    print(f"eval, {ev['episodes']} episodes: serial {ev['serial_episodes_per_s']:.2f} ep/s, ray x{ev['workers']} "
          f"{ev['ray_episodes_per_s']:.2f} ep/s (speedup {ev['speedup']:.2f}x, Ray start {ev['ray_start_s']:.1f} s "
          f"not included), identical figures: {ev['identical']}, "
          f"worker RSS {[round(x) for x in ev['worker_rss_mib']]} MiB")
    for name, r in col["rows"].items():
        print(f"collect {name:>26}: {r['env_steps_per_s']:.1f} env steps/s ({r['updates']} updates)"
              + (f", worker RSS {[round(x) for x in r['worker_rss_mib']]} MiB" if r["worker_rss_mib"] else ""))
    if prof:
        cols = ("busy_ms", "env_step_ms", "env_reset_ms", "policy_ms", "other_ms", "cpu_ms")
        print(f"profile, {prof['episodes_per_worker']} episodes per worker (ms per episode): "
              f"{' '.join(c[:-3] for c in cols)}, torch threads")
        for name, w in [("this process", prof["serial"]["worker"])] + [
                (f"ray worker {i}", w) for i, w in enumerate(prof["ray"]["workers"])]:
            print(f"  {name:>14}: " + " ".join(f"{w[c]:.0f}" for c in cols) + f", {w['torch_threads']}")
        busy = [round(b, 2) for b in prof["ray"]["busy_fraction"]]
        print(f"  speedup {prof['speedup']:.2f}x; Ray workers busy {busy} of the wall time")
    if args.json:
        atomic_write_json(args.json, {"eval": ev, "collect": col, "profile": prof, "revision": git_revision(),
                                      "machine": machine_info(), "run": args.run})
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
