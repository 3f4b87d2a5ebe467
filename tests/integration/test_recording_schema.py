"""One recording schema everywhere: the demo's expert recording, an eval recording and a training
recording are read back and must carry the same entities (robo_asym.evaluation.recording.SCHEMA)."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from robo_asym.config import load_preset
from robo_asym.demo import run_demo
from robo_asym.evaluation import recording
from robo_asym.evaluation.cli import eval_main
from robo_asym.train.loop import Trainer

TASK = "pick_and_place"
README = Path(__file__).resolve().parents[2] / "README.md"


def read(path: Path) -> dict[str, list]:
    """Entity path -> its chunks' record batches (the recording store; the blueprint is apart)."""
    from rerun.chunk import RrdReader

    rows: dict[str, list] = {}
    for chunk in RrdReader(str(path)).stream().to_chunks():
        if chunk.entity_path != "/__properties":
            rows.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())
    return rows


def series(batches: list) -> tuple[np.ndarray, np.ndarray]:
    """(steps, values) of a Scalars entity, in step order."""
    steps = np.concatenate([b.column("step").to_numpy() for b in batches])
    vals = np.concatenate([np.concatenate(b.column("Scalars:scalars").to_pylist()) for b in batches])
    order = np.argsort(steps, kind="stable")
    return steps[order], vals[order]


def components(batches: list) -> set[str]:
    return {f.name for b in batches for f in b.schema if f.metadata.get(b"rerun:kind") == b"data"}


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    d = tmp_path_factory.mktemp("recordings")
    run_demo(d / "demo", task=TASK, episodes=1, seed=0, train=False, image_size=32)
    assert eval_main(["--expert", TASK, "--splits", "train", "--episodes", "1", "--seed", "0",
                      "--rerun", str(d / "eval.rrd"), "--rerun-episodes", "1", "--out", str(d / "eval")]) == 0
    base = load_preset("debug")
    cfg = dataclasses.replace(base, env=base.env.replace(task=TASK, image_size=32))
    train_rrd = Trainer(cfg, d / "run", progress=False).record_rollout()
    return {"demo": read(d / "demo" / "rollouts.rrd"), "eval": read(d / "eval.rrd"), "train": read(train_rrd)}


def test_demo_eval_and_train_recordings_share_one_schema(recordings):
    geoms = f"/{recording.GEOMS}/"
    for name, rows in recordings.items():
        paths = {p for p in rows if not p.startswith(geoms)}
        critic = name == "train"  # the trained run has a critic; the experts have none
        assert paths == recording.entity_paths(episodes=1, critic=critic), name
        for g in ("table0", "object0", "robot0_gripper_link", "robot0_l_gripper_finger_link"):
            assert geoms + g in rows, (name, g)
    demo = recordings["demo"]
    for name in ("eval", "train"):  # the same archetype components on every shared entity
        rows = recordings[name]
        for path in set(demo) & set(rows):
            if not path.startswith("/episodes/"):  # AnyValues: their keys are the values' names
                assert components(demo[path]) == components(rows[path]), (name, path)
    for rows in recordings.values():
        assert {c.split(":")[-1] for c in components(rows["/episodes/0/source"])} >= {"run", "weights", "split"}
        assert components(rows["/action/dx"]) == {"Scalars:scalars"}
        assert components(rows["/world/goal"]) >= {"Points3D:positions"}
        assert components(rows["/camera/image"]) >= {"EncodedImage:blob"}


def test_fingers_close_on_pick_and_goal_height_is_logged(recordings):
    rows = recordings["demo"]  # the scripted expert opens, descends and closes on the block
    steps, left = series(rows["/fingers/left"])
    _, right = series(rows["/fingers/right"])
    _, grip = series(rows["/action/gripper"])
    assert len(steps) == 51 and len(grip) == 50  # T+1 frames, T actions
    closing = np.flatnonzero(grip < 0)
    assert closing.size, "the expert never closed the gripper"
    first_close = closing[0]
    opening = left + right
    assert opening[: first_close + 1].max() > 0.03  # open before the grasp
    assert opening[first_close:].min() < opening[: first_close + 1].max() - 0.02  # closed on the block
    _, height = series(rows["/goal/height"])
    assert np.allclose(height, height[0]) and 0.0 < height[0] < 0.5  # above the table top, one goal per episode


def test_readme_documents_the_schema():
    assert recording.schema_markdown() in README.read_text()


def test_the_3d_view_starts_on_the_workspace(tmp_path):
    """The default blueprint's 3D eye is the one the recorder sets, looking at the table top."""
    from rerun.chunk import RrdReader

    path = tmp_path / "empty.rrd"
    recording.RolloutRecorder(path).close()
    reader = RrdReader(str(path))
    eyes = {}
    for chunk in reader.stream(store=reader.blueprints()[0]).to_chunks():
        if chunk.entity_path.endswith("/EyeControls3D"):
            b = chunk.to_record_batch()
            eyes = {c.split(":")[-1]: np.asarray(b.column(c).to_pylist()[0][0], dtype=np.float64)
                    for c in b.schema.names if c.startswith("EyeControls3D:") and not c.endswith(":kind")}
    np.testing.assert_allclose(eyes["position"], recording.EYE_POSITION, atol=1e-6)
    np.testing.assert_allclose(eyes["look_target"], recording.EYE_TARGET, atol=1e-6)
    target = np.asarray(recording.EYE_TARGET)  # over the table top (x 1.05-1.55, y 0.4-1.1, z 0.4)
    assert 1.05 <= target[0] <= 1.55 and 0.4 <= target[1] <= 1.1 and 0.4 <= target[2] <= 0.8
    assert 0.5 < np.linalg.norm(np.asarray(recording.EYE_POSITION) - target) < 2.0  # close enough to see it
