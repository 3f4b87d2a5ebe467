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
            # AnyValues: their keys are the values' names; a distractor's archetype is the shape each draws
            if not path.startswith(("/episodes/", geoms + "distractor")):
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


# ---------------------------------------------------------------------------------------------- the world
#: heldout with episode seeds 1 and 2 draws [sphere, sphere, cylinder], then [cylinder, sphere, none]: a shape
#: change, a resized and recoloured sphere and a parked slot (the test checks this itself).
HELDOUT_SEED = 1
ARCHETYPE_OF_TYPE = {2: "Ellipsoids3D", 5: "Cylinders3D", 6: "Boxes3D"}  # mjtGeom: SPHERE, CYLINDER, BOX


def latest_at(batches: list, component: str, step: int):
    """``component``'s value at ``step`` as rerun's latest-at reads it: the last row at or before ``step``
    that logs it (null: not logged in that row; an empty list: cleared)."""
    best = None
    for b in batches:
        if component not in b.schema.names:
            continue
        steps = b.column("step").to_pylist() if "step" in b.schema.names else [None] * b.num_rows
        for t, v in zip(steps, b.column(component).to_pylist()):
            if t is None:  # static: wins over every temporal row
                return v
            if v is not None and t <= step and (best is None or t >= best[0]):
                best = (t, v)
    return None if best is None else best[1]


def rgba(packed: int) -> np.ndarray:
    return np.array([(packed >> s) & 255 for s in (24, 16, 8, 0)])


def distractor_model(env) -> dict[str, dict]:
    """Each distractor slot as the env's model has it now: type, size, drawn (geom group 0), colour (its
    material's rgba times its texture's mean colour, uint8) and world pose."""
    import mujoco

    m, out = env.model, {}
    for k in range(3):
        name = f"distractor{k}"
        g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)
        t = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TEXTURE, f"tex_{name}")
        adr, n = m.tex_adr[t], m.tex_height[t] * m.tex_width[t] * m.tex_nchannel[t]
        mean = m.tex_data[adr : adr + n].reshape(-1, m.tex_nchannel[t])[:, :3].mean(axis=0) / 255.0
        mat = m.mat_rgba[m.geom_matid[g]]
        out[name] = {"type": int(m.geom_type[g]), "size": m.geom_size[g].copy(), "drawn": m.geom_group[g] == 0,
                     "colour": np.round(np.concatenate([mat[:3] * mean, mat[3:]]) * 255),
                     "pos": env.data.geom_xpos[g].copy()}
    return out


@pytest.fixture(scope="module")
def heldout(tmp_path_factory):
    """A 2-episode eval recording on heldout, with each episode's first step and distractors as the env's
    model had them when the episode was recorded."""
    d = tmp_path_factory.mktemp("heldout")
    seen = []
    begin = recording.RolloutRecorder.begin_episode

    def spy(self, env, obs, info):
        seen.append((self.global_step, distractor_model(env)))
        begin(self, env, obs, info)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(recording.RolloutRecorder, "begin_episode", spy)
        assert eval_main(["--expert", TASK, "--splits", "heldout", "--episodes", "2", "--seed", str(HELDOUT_SEED),
                          "--rerun", str(d / "eval.rrd"), "--rerun-episodes", "2", "--out", str(d / "eval")]) == 0
    return read(d / "eval.rrd"), seen


def test_each_episode_draws_its_own_distractors(heldout):
    rows, seen = heldout
    assert len(seen) == 2
    (_, first), (_, second) = seen
    # the episodes exercise what matters: spheres and cylinders, a shape change, a resize, a parked slot
    kinds = {ARCHETYPE_OF_TYPE[s["type"]] for ep in (first, second) for s in ep.values() if s["drawn"]}
    assert {"Ellipsoids3D", "Cylinders3D"} <= kinds
    assert any(first[k]["drawn"] and not second[k]["drawn"] for k in first)
    assert any(first[k]["drawn"] and second[k]["drawn"] and first[k]["type"] != second[k]["type"] for k in first)
    same = [k for k in first if first[k]["drawn"] and second[k]["drawn"] and first[k]["type"] == second[k]["type"]]
    assert same and all(not np.allclose(first[k]["size"], second[k]["size"]) for k in same)
    assert all(np.abs(first[k]["colour"] - second[k]["colour"]).max() > 2 for k in same)

    for step, model in seen:
        for name, slot in model.items():
            path = f"/{recording.GEOMS}/{name}"
            drawn = ARCHETYPE_OF_TYPE[slot["type"]] if slot["drawn"] else None
            for archetype in ARCHETYPE_OF_TYPE.values():  # only the slot's own shape is drawn, and only if used
                if archetype != drawn:
                    for field in ("colors", "half_sizes", "radii"):
                        assert not latest_at(rows.get(path, []), f"{archetype}:{field}", step), (step, name, archetype)
            if drawn is None:
                continue
            b = rows[path]
            r, h = slot["size"][0], slot["size"][1]
            if drawn == "Ellipsoids3D":
                np.testing.assert_allclose(latest_at(b, "Ellipsoids3D:half_sizes", step), [[r, r, r]], rtol=1e-6)
            elif drawn == "Cylinders3D":
                np.testing.assert_allclose(latest_at(b, "Cylinders3D:radii", step), [r], rtol=1e-6)
                np.testing.assert_allclose(latest_at(b, "Cylinders3D:lengths", step), [2 * h], rtol=1e-6)
            else:
                np.testing.assert_allclose(latest_at(b, "Boxes3D:half_sizes", step), [slot["size"]], rtol=1e-6)
            (colour,) = latest_at(b, f"{drawn}:colors", step)
            assert np.abs(rgba(colour) - slot["colour"]).max() <= 1, (step, name)
            np.testing.assert_allclose(latest_at(b, "Transform3D:translation", step), [slot["pos"]], atol=1e-6)


def test_geom_rows_stay_batched(heldout):
    """A geom costs one chunk for its shapes and one for its poses, however many episodes; the robot's
    meshes are sent once, a recoloured mesh's later rows carry its colour alone."""
    rows, seen = heldout
    geoms = {p: b for p, b in rows.items() if p.startswith(f"/{recording.GEOMS}/")}
    assert geoms and all(len(b) <= 2 for b in geoms.values())
    mesh = rows[f"/{recording.GEOMS}/robot0_base_link"]
    vertices = [v for b in mesh if "Mesh3D:vertex_positions" in b.schema.names
                for v in b.column("Mesh3D:vertex_positions").to_pylist()]
    assert sum(v is not None for v in vertices) == 1
