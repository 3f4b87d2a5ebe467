"""The CUDA path, checked in one short run on a machine with a GPU (not a test; the project never
needs a GPU to build or pass its tests):

1. trains each critic kind (state, history-state, history) of reach-pixels for a few hundred
   updates on CUDA, in float32 and, where the GPU supports it, with the encoder in bfloat16;
2. renders the push scene with EGL on the GPU and reports image steps/s, with the GL renderer
   string (so a software fallback shows);
3. resumes one CUDA checkpoint on the CPU and trains on from it.

    MUJOCO_GL=egl MUJOCO_EGL_DEVICE_ID=0 .venv/bin/python eval/gpu_check.py --json eval/results/gpu_check.json

``--device cpu`` runs the same steps on the CPU (a dry run of the script itself).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")


def _train_check(device: str, critic: str, precision: str, updates: int, root: Path) -> dict[str, Any]:
    from robo_asym.config import load_preset
    from robo_asym.train.loop import Trainer

    cfg = load_preset("reach-pixels")
    warmup = 500
    # one update per env step after the warm-up: ``updates`` updates in warmup + updates steps
    cfg = dataclasses.replace(cfg, total_steps=warmup + updates, warmup_steps=warmup, updates_per_step=1.0,
                              eval_every=0, eval_episodes=2, eval_splits=("train",), checkpoint_every=0,
                              device=device, demo_episodes=0, rerun_every=0,
                              agent=dataclasses.replace(cfg.agent, critic=critic, bc_weight=0.0,
                                                        encoder_precision=precision))
    run_dir = root / f"{critic}-{precision}"
    t0 = time.perf_counter()
    summary = Trainer(cfg, run_dir, progress=False).run()
    return {"critic": critic, "precision": precision, "device": device, "updates": summary["updates"],
            "updates_per_s": summary["throughput/updates_per_s"], "wall_s": time.perf_counter() - t0,
            "final_critic_loss": summary.get("losses/critic"), "run_dir": str(run_dir)}


def _render_check(seconds: float) -> dict[str, Any]:
    import numpy as np

    import robo_asym

    env = robo_asym.make("push", randomization="train", image_size=84)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    env.step(rng.uniform(-1, 1, 4).astype(np.float32))  # GL context and textures
    renderer = _gl_renderer()
    steps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        _, _, term, trunc, _ = env.step(rng.uniform(-1, 1, 4).astype(np.float32))
        steps += 1
        if term or trunc:
            env.reset()
    rate = steps / (time.perf_counter() - t0)
    env.close()
    return {"image_steps_per_s": rate, "gl_renderer": renderer, "MUJOCO_GL": os.environ.get("MUJOCO_GL"),
            "MUJOCO_EGL_DEVICE_ID": os.environ.get("MUJOCO_EGL_DEVICE_ID")}


def _gl_renderer() -> str:
    try:
        from OpenGL import GL

        value = GL.glGetString(GL.GL_RENDERER)
        return value.decode() if value else "unknown"
    except Exception as exc:  # noqa: BLE001  (reported, not fatal)
        return f"unknown ({type(exc).__name__})"


def _resume_on_cpu(run_dir: Path, total_steps: int) -> dict[str, Any]:
    from robo_asym.train.loop import Trainer

    trainer = Trainer(None, run_dir, resume=True, device="cpu", total_steps=total_steps, progress=False)
    start = trainer.env_steps
    summary = trainer.run()
    return {"resumed_from_env_steps": start, "env_steps": summary["env_steps"], "device": "cpu",
            "finite_losses": all(v == v for k, v in summary.items() if k.startswith("losses/"))}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="cuda", choices=("cuda", "cpu"))
    p.add_argument("--updates", type=int, default=300, help="updates per critic kind and precision")
    p.add_argument("--render-seconds", type=float, default=10.0)
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)

    import torch

    from robo_asym.io import atomic_write_json, git_revision, machine_info

    if args.device == "cuda" and not torch.cuda.is_available():
        print("gpu_check: no CUDA device here (torch.cuda.is_available() is False); "
              "run it on a GPU machine, or pass --device cpu for a dry run", file=sys.stderr)
        return 2
    report: dict[str, Any] = {"revision": git_revision(), "machine": machine_info(), "torch": torch.__version__,
                              "device": args.device}
    if args.device == "cuda":
        report["gpu"] = torch.cuda.get_device_name(0)
    precisions = ["float32"]
    if args.device == "cuda" and torch.cuda.is_bf16_supported(including_emulation=False):
        precisions.append("bfloat16")
    with tempfile.TemporaryDirectory() as tmp:
        rows = [_train_check(args.device, c, prec, args.updates, Path(tmp))
                for c in ("state", "history-state", "history") for prec in precisions]
        report["train"] = rows
        report["resume_on_cpu"] = _resume_on_cpu(Path(rows[0]["run_dir"]), total_steps=500 + args.updates + 50)
    report["render"] = _render_check(args.render_seconds)
    print(f"{'critic':>14} {'precision':>9} {'updates/s':>10}")
    for r in report["train"]:
        print(f"{r['critic']:>14} {r['precision']:>9} {r['updates_per_s']:>10.1f}")
    print(f"render: {report['render']['image_steps_per_s']:.0f} image steps/s on {report['render']['gl_renderer']}")
    print(f"resume on cpu: {report['resume_on_cpu']}")
    if args.json:
        atomic_write_json(args.json, report)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
