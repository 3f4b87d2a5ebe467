"""How much a training run slows when another CPU job runs beside it, and whether torch's intra-op
threads are the cause (not a test). Runs a short reach-pixels training alone, then beside a
competing job (the unit tests), with the training's and the competitor's torch threads at the
machine's CPU count and at 1.

    .venv/bin/python eval/contention_bench.py --steps 2500 --json eval/results/contention.json

Run it alone on the machine: it makes its own contention.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
MINUTES = 1.25  # per case: env steps/s is measured over what ran (warm-up, 1000 steps, then learning)


def _train(out: Path, steps: int, threads: int) -> subprocess.Popen:
    cmd = [str(BIN / "robo-asym"), "train", "--preset", "reach-pixels", "--total-steps", str(steps),
           "--eval-every", "0", "--eval-episodes", "1", "--checkpoint-every", "0", "--torch-threads", str(threads),
           "--time-limit-minutes", str(MINUTES),
           "--out", str(out), "--no-progress"]
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            env={**os.environ, "OMP_NUM_THREADS": str(threads)})


def _competitor(threads: int) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "tests/unit"]
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env={**os.environ, "OMP_NUM_THREADS": str(threads)})


def _case(tmp: Path, name: str, steps: int, train_threads: int, other_threads: int | None) -> dict[str, Any]:
    out = tmp / name.replace(" ", "_")
    t0 = time.perf_counter()
    other = _competitor(other_threads) if other_threads is not None else None
    other_s = None
    train = _train(out, steps, train_threads)
    while train.poll() is None:
        if other is not None and other.poll() is not None and other_s is None:
            other_s = time.perf_counter() - t0
            other = _competitor(other_threads)  # keep the contention up for the whole training
        time.sleep(0.2)
    if train.returncode != 0:
        raise RuntimeError(f"{name}: train failed: {train.stderr.read().decode()[-1500:]}")
    if other is not None:
        other.kill()
        other.wait()
    final = json.loads((out / "summary.json").read_text())["final"]
    return {"case": name, "train_threads": train_threads, "competitor_threads": other_threads,
            "env_steps_per_s": final["charts/sps"], "updates_per_s": final["throughput/updates_per_s"],
            "competitor_first_pass_s": other_s}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=2500)
    p.add_argument("--json", default=None)
    args = p.parse_args()
    from robo_asym.io import atomic_write_json, git_revision, machine_info

    n = len(os.sched_getaffinity(0))
    t0 = time.perf_counter()
    alone = _competitor(n)
    alone.wait()
    tests_alone_s = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:
        rows = [_case(Path(tmp), f"alone, {n} threads", args.steps, n, None),
                _case(Path(tmp), "alone, 1 thread", args.steps, 1, None),
                _case(Path(tmp), f"beside tests, {n}+{n} threads", args.steps, n, n),
                _case(Path(tmp), "beside tests, 1+1 threads", args.steps, 1, 1)]
    print(f"{'case':>30} {'env steps/s':>12} {'updates/s':>10} {'tests pass (s)':>15}")
    for r in rows:
        other = f"{r['competitor_first_pass_s']:.0f}" if r["competitor_first_pass_s"] else "-"
        print(f"{r['case']:>30} {r['env_steps_per_s']:>12.1f} {r['updates_per_s']:>10.1f} {other:>15}")
    print(f"tests/unit alone ({n} threads): {tests_alone_s:.0f} s")
    if args.json:
        atomic_write_json(args.json, {"rows": rows, "steps": args.steps, "preset": "reach-pixels",
                                      "tests_unit_alone_s": tests_alone_s,
                                      "revision": git_revision(), "machine": machine_info()})
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
