"""The quick-start job: a short randomised rollout of the scripted expert, saved as a PNG contact sheet,
per-episode JSON and a rerun recording."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from robo_asym.io import atomic_write, atomic_write_json


def run_demo(out: str | Path, task: str = "push", episodes: int = 2, seed: int = 0) -> dict:
    import cv2

    import robo_asym
    from robo_asym.experts import scripted

    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    env = robo_asym.make(task, randomization="train", image_size=84)
    expert = scripted(task)
    summary = {"task": task, "seed": seed, "episodes": []}
    sheets = []
    frames_log = []
    for ep in range(episodes):
        obs, info = env.reset(seed=seed + ep)
        expert.reset()
        frames, actions, rewards = [obs["image"]], [], []
        for _ in range(50):
            a = expert.act(obs)
            obs, r, term, trunc, info = env.step(a)
            frames.append(obs["image"])
            actions.append(a)
            rewards.append(r)
            if term or trunc:
                break
        summary["episodes"].append(
            {"success": info["is_success"], "return": float(np.sum(rewards)), "domain": info["domain"]}
        )
        sheets.append(np.concatenate(frames[::5][:10], axis=1))
        frames_log.append((np.stack(frames), np.stack(actions), np.array(rewards)))
        print(f"episode {ep}: success={info['is_success']:.0f} return={np.sum(rewards):.0f} "
              f"table texture={info['domain'].get('texture/table/family')}")
    env.close()
    sheet = cv2.cvtColor(np.concatenate(sheets, axis=0), cv2.COLOR_RGB2BGR)
    ok, png = cv2.imencode(".png", sheet)
    atomic_write(out / "rollouts.png", lambda f: f.write(png.tobytes()))
    _write_rerun(out / "rollouts.rrd", frames_log)
    atomic_write_json(out / "summary.json", summary)
    print(f"wrote {out / 'rollouts.png'}, {out / 'rollouts.rrd'}, {out / 'summary.json'}")
    return summary


def _write_rerun(path: Path, episodes) -> None:
    import rerun as rr

    rec = rr.RecordingStream("robo_asym_demo")
    tmp = path.with_name(f".{path.name}.tmp")
    rec.save(str(tmp))
    step = 0
    for ep, (frames, actions, rewards) in enumerate(episodes):
        for t, frame in enumerate(frames):
            rec.set_time("step", sequence=step)
            rec.log("camera/image", rr.Image(frame).compress(jpeg_quality=90))
            rec.log("episode", rr.Scalars(float(ep)))
            if t < len(actions):
                for i, name in enumerate("xyzg"):
                    rec.log(f"action/{name}", rr.Scalars(float(actions[t][i])))
                rec.log("reward", rr.Scalars(float(rewards[t])))
            step += 1
    rec.flush()
    rec.disconnect()
    tmp.replace(path)
