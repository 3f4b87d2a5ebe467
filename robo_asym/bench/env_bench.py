"""``robo-asym bench env``: image steps/s of our env vs the gymnasium-robotics render path, and the limits.

Measures, in one process and one run: our env with ``train`` randomisation (or ``randomization``: e.g.
``heldout-photo`` for photo textures; every split but ``none`` has distractors) at 84x84; gymnasium-
robotics ``FetchPush-v4`` with ``render_mode="rgb_array"`` at the same size (step + render: the path a
user takes today); physics only (our env, ``obs_mode="state"``); render only; reset with full
randomisation.

Where gymnasium-robotics cannot run (not installed, or its Fetch envs broken on this MuJoCo: see
:func:`robo_asym.bench.gym_robotics_rate.unsupported_reason`), its rows are skipped and the report's
``results["gymnasium_robotics_skipped"]`` says why; our own measurements still run.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from robo_asym.bench.gym_robotics_rate import gym_robotics_rate, unsupported_reason
from robo_asym.io import atomic_write_json, git_revision, machine_info


def _rate(fn, seconds: float) -> tuple[float, int]:
    n, t0 = 0, time.perf_counter()
    while True:
        fn()
        n += 1
        dt = time.perf_counter() - t0
        if dt >= seconds:
            return n / dt, n


def _stepper(env: Any, actions: np.ndarray, seed: int) -> Callable[[], None]:
    """Reset ``env`` with ``seed`` and return a function that steps it through ``actions`` (cycling),
    resetting (unseeded) whenever an episode ends."""
    env.reset(seed=seed)
    i = [0]

    def step():
        _, _, term, trunc, _ = env.step(actions[i[0] % len(actions)])
        i[0] += 1
        if term or trunc:
            env.reset()

    return step


def run_env_bench(task: str = "push", image_size: int = 84, seconds: float = 5.0, seed: int = 0,
                  randomization: str = "train") -> dict[str, Any]:
    import robo_asym
    from robo_asym.randomisation import get_split

    get_split(randomization)  # an unknown split fails here, naming the valid ones, before any env is built

    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1, 1, size=(4096, 4)).astype(np.float32)
    results: dict[str, Any] = {}

    ours = robo_asym.make(task, randomization=randomization, image_size=image_size)
    _stepper(ours, actions, seed)()  # warm-up: GL context
    results["ours_image_steps_per_s"], _ = _rate(_stepper(ours, actions, seed), seconds)

    state_env = robo_asym.make(task, randomization=randomization, obs_mode="state")
    results["physics_only_steps_per_s"], _ = _rate(_stepper(state_env, actions, seed), seconds)

    ours.reset(seed=seed)
    results["render_only_frames_per_s"], _ = _rate(lambda: ours.renderer.render(ours.data), seconds)

    results.update(_reset_ms(ours, seed))
    ours.close()

    results.update(_gym_robotics_results(task, image_size, seconds, seed, results["ours_image_steps_per_s"]))
    return {
        "benchmark": "env",
        "task": task,
        "randomization": randomization,
        "image_size": image_size,
        "seconds_per_measure": seconds,
        "seed": seed,
        "revision": git_revision(),
        "machine": machine_info(),
        "targets": {"ours_image_steps_per_s": image_steps_target(randomization),
                    "speedup_vs_gymnasium_robotics": ">= 4", "reset_ms_mean": "<= 25"},
        "results": results,
    }


def image_steps_target(randomization: str) -> str:
    """The image steps/s target of a split: >= 190 for the env layer's splits, >= 180 with heldout-photo's
    photo textures (the transfer issue's target, which costs texture uploads and distractor contacts)."""
    return ">= 180" if randomization == "heldout-photo" else ">= 190"


def _reset_ms(env: Any, seed: int, n: int = 100) -> dict[str, float]:
    """Mean and 95th percentile of ``n`` seeded resets (seeds ``seed .. seed + n - 1``), in ms."""
    reset_times = []
    for k in range(n):
        t0 = time.perf_counter()
        env.reset(seed=seed + k)
        reset_times.append(time.perf_counter() - t0)
    return {
        "reset_ms_mean": 1e3 * float(np.mean(reset_times)),
        "reset_ms_p95": 1e3 * float(np.percentile(reset_times, 95)),
    }


def _gym_robotics_skip_reason() -> str | None:
    """Why the gymnasium-robotics comparison cannot run here (one line), or None if it can."""
    from importlib.metadata import PackageNotFoundError

    try:
        return unsupported_reason()
    except PackageNotFoundError:
        return "gymnasium-robotics is not installed (`make setup` installs it)"


def _gym_robotics_results(
    task: str, image_size: int, seconds: float, seed: int, ours_steps_per_s: float
) -> dict[str, Any]:
    """gymnasium-robotics image steps/s, in its own process and in this one, and our speed-ups; or, where it
    cannot run, only ``{"gymnasium_robotics_skipped": reason}``."""
    reason = _gym_robotics_skip_reason()
    if reason is not None:
        return {"gymnasium_robotics_skipped": reason}
    # gymnasium-robotics as a user runs it today: its own process, MUJOCO_GL=egl and nothing else
    # (no LP_NUM_THREADS, its default MSAA and shadows). Also measured in this process, where it
    # shares our LP_NUM_THREADS=0, for a like-for-like view.
    own = _gym_robotics_subprocess(task, image_size, seconds, seed)
    same = gym_robotics_rate(task, image_size, seconds, seed)
    return {
        "gymnasium_robotics_image_steps_per_s": own,
        "gymnasium_robotics_same_process_steps_per_s": same,
        "speedup_vs_gymnasium_robotics": ours_steps_per_s / own,
        "speedup_vs_gymnasium_robotics_same_process": ours_steps_per_s / same,
    }


def _gym_robotics_subprocess(task: str, image_size: int, seconds: float, seed: int) -> float:
    import os
    import subprocess
    import sys

    from robo_asym.bench import gym_robotics_rate as module

    env = {k: v for k, v in os.environ.items() if k not in ("LP_NUM_THREADS", "PYOPENGL_PLATFORM")}
    env["MUJOCO_GL"] = "egl"
    cmd = [sys.executable, module.__file__, task, str(image_size), str(seconds), str(seed)]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    if out.returncode != 0:
        raise RuntimeError(f"gymnasium-robotics benchmark failed:\n{out.stderr[-2000:]}")
    return float(out.stdout.strip().splitlines()[-1])


def print_table(report: dict[str, Any]) -> str:
    r = report["results"]
    split = report.get("randomization", "train")
    rows = [(f"ours, {split} randomisation, image steps/s", f"{r['ours_image_steps_per_s']:.1f}",
             image_steps_target(split))]
    skipped = r.get("gymnasium_robotics_skipped")
    if skipped is None:
        rows += [
            ("gymnasium-robotics step+render (own process), steps/s",
             f"{r['gymnasium_robotics_image_steps_per_s']:.1f}", ""),
            ("speed-up", f"{r['speedup_vs_gymnasium_robotics']:.2f}x", ">= 4x"),
            ("gymnasium-robotics, same process (LP_NUM_THREADS=0)",
             f"{r['gymnasium_robotics_same_process_steps_per_s']:.1f}", ""),
            ("speed-up vs same process", f"{r['speedup_vs_gymnasium_robotics_same_process']:.2f}x", ""),
        ]
    rows += [
        ("physics only (state obs), steps/s", f"{r['physics_only_steps_per_s']:.1f}", "limit"),
        ("render only, frames/s", f"{r['render_only_frames_per_s']:.1f}", "limit"),
        ("reset with full randomisation, ms (mean / p95)",
         f"{r['reset_ms_mean']:.1f} / {r['reset_ms_p95']:.1f}", "<= 25"),
    ]
    w = max(len(a) for a, _, _ in rows)
    size = report["image_size"]
    lines = [f"env benchmark: task={report['task']} split={report.get('randomization', 'train')} {size}x{size} "
             f"rev={report['revision']}"]
    lines += [f"{a:<{w}}  {b:>14}  {c}" for a, b, c in rows]
    if skipped is not None:
        lines.append(f"gymnasium-robotics comparison skipped: {skipped}")
    return "\n".join(lines)


def main(task: str, json_path: str | None, seconds: float, image_size: int,
         randomization: str = "train") -> dict[str, Any]:
    report = run_env_bench(task=task, seconds=seconds, image_size=image_size, randomization=randomization)
    print(print_table(report))
    if json_path:
        atomic_write_json(json_path, report)
        print(f"wrote {json_path}")
    return report
