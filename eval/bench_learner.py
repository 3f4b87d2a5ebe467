"""Learner throughput per critic variant, actor inference time, and exported Policy.act latency (CPU).

    .venv/bin/python eval/bench_learner.py [--batch 32 --seq-len 8 --image-size 84] [--json eval/results/learner.json]
        [--precisions float32,bfloat16] [--critics state,history-state,history]

It sets glibc's allocator as training does (robo_asym.malloc); ROBO_ASYM_MALLOC=system measures without.

Updates run on synthetic replay data of the real shapes (throughput does not depend on the values);
the update mix follows TD3's policy delay (one actor update per two critic updates).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

import robo_asym  # noqa: F401
from robo_asym.algorithms import AgentConfig, AsymmetricAgent
from robo_asym.io import atomic_write_json, git_revision, machine_info
from robo_asym.malloc import keep_freed_memory
from robo_asym.networks import native_bfloat16
from robo_asym.replay import EpisodeReplay, relabel
from robo_asym.rewards import sparse_goal_reward
from robo_asym.specs import ObsSpec


def fake_replay(spec: ObsSpec, rng: np.random.Generator, episodes: int = 20) -> EpisodeReplay:
    rep = EpisodeReplay(spec, 51 * episodes)
    T = 50
    for _ in range(episodes):
        obs = {k: (rng.integers(0, 255, (T + 1, *shape), dtype=np.uint8) if dtype == np.uint8
                   else rng.standard_normal((T + 1, *shape)).astype(np.float32))
               for k, (shape, dtype) in spec.shapes().items()}
        rep.add_episode({"obs": obs, "action": rng.uniform(-1, 1, (T, 4)).astype(np.float32)})
    return rep


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--batch", type=int, default=32)
    p.add_argument("--seq-len", type=int, default=8)
    p.add_argument("--image-size", type=int, default=84)
    p.add_argument("--updates", type=int, default=20)
    p.add_argument("--json", default="eval/results/learner.json")
    p.add_argument("--precisions", default="float32", help="encoder precisions, comma-separated (float32, bfloat16)")
    p.add_argument("--critics", default="state,history-state,history")
    args = p.parse_args()
    keep_freed_memory()  # as training does; ROBO_ASYM_MALLOC=system measures glibc's defaults
    precisions = [x.strip() for x in args.precisions.split(",") if x.strip()]
    critics = [x.strip() for x in args.critics.split(",") if x.strip()]
    for prec in precisions:  # bad names fail here, before any update
        AgentConfig(encoder_precision=prec)
    for critic in critics:
        AgentConfig(critic=critic)
    rng = np.random.default_rng(0)
    s = args.image_size
    spec = ObsSpec(image_shape=(s, s, 3), proprio_dim=10, state_dim=25)
    rep = fake_replay(spec, rng)
    results = {}
    native = native_bfloat16(torch.device("cpu"))
    print(f"torch threads: {torch.get_num_threads()}; batch {args.batch} x seq {args.seq_len}, {s}x{s}; "
          f"CPU {torch.backends.cpu.get_cpu_capability()}, native bfloat16: {native}")
    if "bfloat16" in precisions and native is False:
        print("  (bfloat16 is emulated on this CPU: its rows measure the emulation; `train` refuses it here)")
    print(f"{'critic':>16} {'precision':>9} {'updates/s':>10} {'ms/update':>10} {'act ms':>8}")
    for prec, critic in [(p_, c) for p_ in precisions for c in critics]:
        cfg = AgentConfig(critic=critic, encoder_precision=prec)
        agent = AsymmetricAgent(cfg, spec, torch.device("cpu"), torch.Generator().manual_seed(0))

        def one() -> None:
            b = relabel(rep.sample(args.batch, args.seq_len, rng), "future", 4, rng, sparse_goal_reward)
            agent.update(b, update_actor=agent.num_updates % agent.policy_delay == 0)

        for _ in range(2):
            one()
        t0 = time.perf_counter()
        for _ in range(args.updates):
            one()
        dt = (time.perf_counter() - t0) / args.updates
        obs = {"image": np.zeros((1, s, s, 3), np.uint8), "proprio": np.zeros((1, 10), np.float32),
               "desired_goal": np.zeros((1, 3), np.float32)}
        h, first = agent.initial_hidden(1), np.ones(1, bool)
        for _ in range(5):
            agent.act(obs, h, first, explore=False)
        t0 = time.perf_counter()
        for _ in range(200):
            _, h = agent.act(obs, h, first, explore=False)
        act_ms = (time.perf_counter() - t0) / 200 * 1e3
        key = critic if prec == "float32" else f"{critic}/{prec}"
        results[key] = {"updates_per_s": 1 / dt, "ms_per_update": dt * 1e3, "act_ms": act_ms,
                        "encoder_precision": prec}
        print(f"{critic:>16} {prec:>9} {1 / dt:>10.2f} {dt * 1e3:>10.0f} {act_ms:>8.2f}")
        if critic == "state" and prec == precisions[0]:
            from robo_asym.deploy import Policy
            from robo_asym.deploy.export import export_policy
            from robo_asym.train.checkpoint import save_checkpoint

            with tempfile.TemporaryDirectory() as d:
                from robo_asym.config import TrainConfig
                from robo_asym.envs import EnvConfig

                save_checkpoint(Path(d) / "c.pt", {"version": robo_asym.__version__, "config": TrainConfig(
                    env=EnvConfig(image_size=s), agent=agent.cfg).to_dict(), "obs_spec": spec.to_dict(), "task": "push",
                    "agent": agent.state_dict()})
                policy = Policy.load(export_policy(Path(d) / "c.pt", Path(d) / "p.pt"))
                frame = rng.integers(0, 255, (480, 640, 3), dtype=np.uint8)
                for _ in range(10):
                    policy.act(frame, np.zeros(10), np.zeros(3), color="bgr")
                lat = []
                for _ in range(300):
                    t0 = time.perf_counter()
                    policy.act(frame, np.zeros(10), np.zeros(3), color="bgr")
                    lat.append(time.perf_counter() - t0)
                lat_ms = np.array(lat) * 1e3
                results["policy_act"] = {"input": "640x480 BGR frame (resize + colour conversion included)",
                                         "ms_mean": float(lat_ms.mean()), "ms_p50": float(np.median(lat_ms)),
                                         "ms_p95": float(np.percentile(lat_ms, 95))}
                print(f"Policy.act (640x480 BGR in, batch 1): mean {lat_ms.mean():.2f} ms, "
                      f"p95 {np.percentile(lat_ms, 95):.2f} ms")
    atomic_write_json(args.json, {"benchmark": "learner", "batch": args.batch, "seq_len": args.seq_len,
                                  "image_size": s, "torch_threads": torch.get_num_threads(),
                                  "native_bfloat16": native,
                                  "revision": git_revision(), "machine": machine_info(), "results": results})
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
