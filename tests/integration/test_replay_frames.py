"""Frames from a saved replay: the perception probe's --replay (eval/perception_probe.py) and the streamed
row reader under it (robo_asym.replay.buffer.npz_rows)."""


import numpy as np
import pytest
from eval_scripts import load_eval_script

from robo_asym.replay.buffer import npz_rows

EPISODES, STEPS, SIZE = 23, 6, 8


def _probe():
    return load_eval_script("perception_probe")


def _write_replay(tmp_path, size=SIZE):
    """A replay file in --save-replay's layout whose every frame says which (episode, step) it is: its
    pixels are ``episode * 10 + step`` and its block sits at (episode, step, 0.4)."""
    i, t = np.meshgrid(np.arange(EPISODES), np.arange(STEPS + 1), indexing="ij")
    image = np.broadcast_to((i * 10 + t).astype(np.uint8)[..., None, None, None], (EPISODES, STEPS + 1, size, size, 3))
    state = np.zeros((EPISODES, STEPS + 1, 25), np.float32)
    state[..., 3], state[..., 4], state[..., 5] = i, t, 0.4
    proprio = np.zeros((EPISODES, STEPS + 1, 10), np.float32)
    lengths = np.full(EPISODES, STEPS, np.int64)
    lengths[4] = 3  # a short episode: its steps 4-6 are empty slots and never drawn
    path = tmp_path / "checkpoints" / "replay-0000000100.npz"
    path.parent.mkdir()
    np.savez(path, **{"obs.image": np.ascontiguousarray(image), "obs.state": state, "obs.proprio": proprio,
                      "obs.achieved_goal": state[..., 3:6].copy(), "length": lengths,
                      "ring.num_filled": np.asarray(EPISODES)})
    return path


@pytest.fixture()
def replay(tmp_path):
    return _write_replay(tmp_path)


def test_npz_rows_streams_each_episode(replay):
    with np.load(replay) as z:
        whole = z["obs.image"]
    rows = list(npz_rows(replay, "obs.image"))
    assert len(rows) == EPISODES and all(np.array_equal(r, w) for r, w in zip(rows, whole, strict=True))
    with pytest.raises(ValueError, match="has no 'obs.missing'"):
        next(npz_rows(replay, "obs.missing"))


def test_replay_frames_pair_each_image_with_its_block_and_hold_out_every_tenth_episode(replay):
    probe = _probe()
    assert probe.replay_file(replay.parent.parent) == replay  # a run directory finds its replay
    train_img, train_pos, test_img, test_pos, test_eps = probe.replay_frames(replay, 100, 12, seed=0,
                                                                             image_size=SIZE)
    np.testing.assert_array_equal(test_eps, test_pos[:, 0].astype(int))  # each test frame's own episode
    assert train_img.shape == (100, SIZE, SIZE, 3) and test_img.shape == (12, SIZE, SIZE, 3)
    for img, pos in ((train_img, train_pos), (test_img, test_pos)):
        # the image of frame (episode, step) came with that frame's block position
        np.testing.assert_array_equal(img[:, 0, 0, 0], (pos[:, 0] * 10 + pos[:, 1]).astype(np.uint8))
        assert np.all(pos[:, 2] == np.float32(0.4))
    train_set, test_set = set(train_pos[:, 0].astype(int)), set(test_pos[:, 0].astype(int))
    assert test_set <= {9, 19} and not train_set & {9, 19}
    assert len({(int(e), int(s)) for e, s in train_pos[:, :2]}) == 100  # no frame drawn twice
    short = train_pos[train_pos[:, 0] == 4]
    assert np.all(short[:, 1] <= 3)  # only the stored steps of a short episode
    _, none, only_test, only_test_pos, _ = probe.replay_frames(replay, 0, 12, seed=0, image_size=SIZE)
    assert none.shape == (0, 6) and only_test.shape == (12, SIZE, SIZE, 3)  # a test row alone
    np.testing.assert_array_equal(only_test_pos, test_pos)  # the same test frames whatever trains
    again = probe.replay_frames(replay, 100, 12, seed=0, image_size=SIZE)
    assert all(np.array_equal(a, b)
               for a, b in zip(again, (train_img, train_pos, test_img, test_pos, test_eps), strict=True))


def test_replay_frames_refuse_what_does_not_fit(replay, tmp_path):
    probe = _probe()
    with pytest.raises(ValueError, match="15 frames asked, 14 stored in its held-out episodes"):
        probe.replay_frames(replay, 10, 15, seed=0, image_size=SIZE)
    with pytest.raises(ValueError, match="the probe's --image-size 84"):
        probe.replay_frames(replay, 10, 5, seed=0, image_size=84)
    with pytest.raises(ValueError, match="no checkpoints/replay-"):
        (tmp_path / "empty").mkdir()
        probe.replay_file(tmp_path / "empty")


def test_a_probe_trains_on_a_replay_and_reports_its_held_out_row(tmp_path):
    run = _write_replay(tmp_path, size=32).parent.parent
    report = _probe().main(["--replay", str(run), "--train-on", "replay", "--task", "push", "--image-size", "32",
                            "--frames", "20", "--test-frames", "6", "--updates", "2", "--batch", "4",
                            "--test-splits", "train", "--encoder-channels", "8", "--feature-dim", "16",
                            "--torch-threads", "1", "--json", str(tmp_path / "probe.json")])
    assert report["train_on"] == "replay" and report["replay"].endswith("replay-0000000100.npz")
    assert set(report["results"]) == {"replay", "train"}
    assert all(np.isfinite(r["error_cm"]) and r["p90_cm"] >= r["median_cm"] for r in report["results"].values())


def test_error_row_splits_an_episode_offset_from_the_jitter_around_it():
    probe = _probe()
    offsets = np.array([[3.0, 0.0, 0.0], [0.0, -4.0, 0.0]])
    jitter = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]] * 2)
    errors = np.repeat(offsets, 2, axis=0) + jitter  # two frames per episode
    row = probe.error_row(errors, episodes=np.array([0, 0, 1, 1]))
    assert row["bias_cm"] == pytest.approx(3.5) and row["jitter_cm"] == pytest.approx(1.0)
    assert row["error_cm"] == pytest.approx(np.linalg.norm(errors, axis=1).mean())
    assert "bias_cm" not in probe.error_row(errors)  # without episodes: the distances only
    np.testing.assert_array_equal(probe.rendered_episodes(7, "expert"), [0, 0, 0, 0, 0, 1, 1])
