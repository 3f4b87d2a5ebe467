"""The quick-start job (``make demo``), on the default push scene:

1. a randomised rollout of the scripted expert: ``rollouts.png`` (contact sheet), ``rollouts.rrd``;
2. a short training run (the ``debug`` preset moved to push; seconds, not a trained policy): ``run/``;
3. ``robo-asym eval`` of that run beside the expert on none/train/heldout, with a rerun recording: ``eval/``;
4. ``robo-asym export`` of its actor: ``policy.pt``;
5. every shipped policy (``assets/policies/*.pt``, trained policies with model cards) evaluated on
   train, heldout and heldout-photo through ``robo_asym.Policy``, two episodes of each recorded:
   ``shipped/<name>/``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from robo_asym.io import atomic_write, atomic_write_json


def run_demo(out: str | Path, task: str = "push", episodes: int = 2, seed: int = 0, train: bool = True,
             image_size: int = 84) -> dict:
    """Steps 1 to 5 above (1 only without ``train``). The expert's recording uses eval's recorder and
    schema (:mod:`robo_asym.evaluation.recording`), labelled ``run=expert:<task>, split=train``."""
    import cv2

    import robo_asym
    from robo_asym.evaluation.recording import RolloutRecorder
    from robo_asym.experts import scripted

    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    env = robo_asym.make(task, randomization="train", image_size=image_size)
    expert = scripted(task)
    summary = {"task": task, "seed": seed, "episodes": []}
    sheets = []
    recorder = RolloutRecorder(out / "rollouts.rrd", application_id="robo_asym_demo")
    recorder.set_source(run=f"expert:{task}", weights="expert", split="train")
    try:
        for ep in range(episodes):
            obs, info = env.reset(seed=seed + ep)
            expert.reset()
            recorder.begin_episode(env, obs, info)
            frames, rewards = [obs["image"]], []
            for _ in range(env.unwrapped.task.max_episode_steps):
                a = expert.act(obs)
                obs, r, term, trunc, info = env.step(a)
                recorder.step(env, a, r, obs, info)
                frames.append(obs["image"])
                rewards.append(r)
                if term or trunc:
                    break
            recorder.end_episode()
            summary["episodes"].append(
                {"success": info["is_success"], "return": float(np.sum(rewards)), "domain": info["domain"]}
            )
            sheets.append(frames)
            print(f"episode {ep}: success={info['is_success']:.0f} return={np.sum(rewards):.0f} "
                  f"table texture={info['domain'].get('texture/table/family')}")
    finally:
        recorder.close()
    env.close()
    sheet = cv2.cvtColor(contact_sheet(sheets, [episode_label(i, e) for i, e in enumerate(summary["episodes"])]),
                         cv2.COLOR_RGB2BGR)
    ok, png = cv2.imencode(".png", sheet)
    atomic_write(out / "rollouts.png", lambda f: f.write(png.tobytes()))
    atomic_write_json(out / "summary.json", summary)
    print(f"wrote {out / 'rollouts.png'}, {out / 'rollouts.rrd'}, {out / 'summary.json'}")
    if train:
        _train_eval_export(out, task, seed)
        evaluate_shipped_policies(out / "shipped", seed)
    return summary


POLICY_DIR = Path(__file__).resolve().parents[1] / "assets" / "policies"


def evaluate_shipped_policies(out: Path, seed: int = 0, policy_dir: Path | None = None,
                              episodes: int = 10) -> list[Path]:
    """``robo-asym eval`` of each shipped policy on train, heldout and heldout-photo, with a recording of
    its first two episodes on each; returns the eval folders (none when no policy is shipped)."""
    from robo_asym.evaluation.cli import eval_main

    policies = sorted(Path(policy_dir or POLICY_DIR).glob("*.pt"))
    if not policies:
        print(f"no trained policy is shipped in {policy_dir or POLICY_DIR} yet")
    done = []
    for policy in policies:
        where = out / policy.stem
        print(f"evaluating the shipped policy {policy.name} (its model card: {policy.with_suffix('.md').name})")
        if eval_main([str(policy), "--splits", "train,heldout,heldout-photo", "--episodes", str(episodes),
                      "--seed", str(seed), "--rerun", str(where / "rollouts.rrd"), "--rerun-episodes", "2",
                      "--out", str(where)]) != 0:
            raise RuntimeError(f"demo evaluation of {policy} failed")
        done.append(where)
    return done


SHEET_EVERY, SHEET_COLUMNS = 5, 10  # rollouts.png: every 5th frame, 10 columns (steps 0-45)
SHEET_HEADER, SHEET_MARGIN = 18, 100  # pixels above the columns (step labels) and left of the rows (episode labels)


def episode_label(index: int, episode: dict) -> list[str]:
    """The lines at the left of an episode's row: index, success, the table's texture family."""
    family = (episode.get("domain") or {}).get("texture/table/family", "?")
    return [f"episode {index}", "success" if episode.get("success") else "failure", f"table: {family}"]


def contact_sheet(episodes: list[list[np.ndarray]], labels: list[list[str]], every: int = SHEET_EVERY,
                  columns: int = SHEET_COLUMNS) -> np.ndarray:
    """RGB contact sheet: a row per episode (its ``labels`` lines at the left), a column per ``every``-th
    frame (step numbers above); columns an episode did not reach stay blank."""
    import cv2

    h, w = episodes[0][0].shape[:2]
    sheet = np.full((SHEET_HEADER + h * len(episodes), SHEET_MARGIN + w * columns, 3), 255, np.uint8)
    font, scale, ink = cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0)
    for j in range(columns):
        cv2.putText(sheet, f"step {j * every}", (SHEET_MARGIN + j * w + 6, SHEET_HEADER - 5), font, scale, ink, 1,
                    cv2.LINE_AA)
    for i, (frames, lines) in enumerate(zip(episodes, labels)):
        top = SHEET_HEADER + i * h
        for j, frame in enumerate(frames[::every][:columns]):
            sheet[top:top + h, SHEET_MARGIN + j * w:SHEET_MARGIN + (j + 1) * w] = frame
        for k, line in enumerate(lines):
            cv2.putText(sheet, line, (4, top + 18 + 16 * k), font, scale, ink, 1, cv2.LINE_AA)
    return sheet


def _train_eval_export(out: Path, task: str, seed: int) -> None:
    import dataclasses

    from robo_asym.config import load_preset
    from robo_asym.deploy.export import export_policy
    from robo_asym.evaluation.cli import eval_main
    from robo_asym.train.loop import Trainer

    base = load_preset("debug")
    cfg = dataclasses.replace(base, env=base.env.replace(task=task), seed=seed, total_steps=500,
                              eval_splits=("train",))
    print(f"training the debug preset on {task} for {cfg.total_steps} steps (a smoke run, not a trained policy)")
    Trainer(cfg, out / "run", overwrite=True, progress=False).run()
    code = eval_main([str(out / "run"), "--expert", task, "--episodes", "4", "--seed", str(seed),
                      "--out", str(out / "eval"), "--rerun", str(out / "eval" / "rollouts.rrd"),
                      "--rerun-episodes", "1"])
    if code != 0:
        raise RuntimeError("demo evaluation failed")
    print(f"wrote {export_policy(out / 'run', out / 'policy.pt')}")
    print(f"view the recordings with: robo-asym view {out / 'eval' / 'rollouts.rrd'}")
