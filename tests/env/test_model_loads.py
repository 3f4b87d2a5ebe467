"""Fails loudly if the Fetch model stops loading: ours on every supported MuJoCo, gymnasium-robotics' wherever
:func:`robo_asym.bench.gym_robotics_rate.unsupported_reason` says it can run (it cannot on mujoco >= 3.12 with
gymnasium-robotics 1.4.2; ``make setup`` keeps mujoco 3.11 so the comparison runs)."""

from importlib.metadata import PackageNotFoundError

import gymnasium as gym
import mujoco
import pytest

import robo_asym
from robo_asym.bench.gym_robotics_rate import unsupported_reason
from robo_asym.envs import TASKS
from robo_asym.scenes import build_model


@pytest.mark.parametrize("task", sorted(TASKS))
def test_our_scene_compiles(task):
    spec = TASKS[task]
    model = build_model(has_object=spec.has_object, gripper_actuated=spec.gripper_actuated)
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "robot0:gripper_link") >= 0
    assert (mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "object0") >= 0) == spec.has_object
    assert model.nu == (2 if spec.gripper_actuated else 0)


def test_gymnasium_robotics_fetch_builds():
    """gymnasium-robotics' FetchPush builds and resets wherever ``unsupported_reason()`` lets it run; where it
    says the pair of versions is broken (1.4.2 on mujoco >= 3.12), the test skips with that reason."""
    try:
        reason = unsupported_reason()  # reads the installed versions without importing gymnasium-robotics
    except PackageNotFoundError:
        reason = "gymnasium-robotics is not installed"
    if reason is not None:
        pytest.skip(reason)
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    env = gym.make("FetchPush-v4")
    obs, _ = env.reset(seed=0)
    assert obs["observation"].shape == (25,)
    env.close()


def test_env_bench_skips_the_gymnasium_robotics_comparison_where_it_cannot_run(monkeypatch):
    """``robo-asym bench env`` records why it skipped gymnasium-robotics, and its table says so (nothing runs)."""
    from robo_asym.bench import env_bench

    why = "gymnasium-robotics 1.4.2 cannot build its Fetch envs on mujoco 4.1.0 (test)"
    monkeypatch.setattr(env_bench, "unsupported_reason", lambda: why)
    monkeypatch.setattr(env_bench, "gym_robotics_rate", lambda *a: pytest.fail("ran gymnasium-robotics"))
    results = {"ours_image_steps_per_s": 200.0, "physics_only_steps_per_s": 900.0, "render_only_frames_per_s": 300.0,
               "reset_ms_mean": 20.0, "reset_ms_p95": 24.0}
    results.update(env_bench._gym_robotics_results("push", 84, 0.01, 0, results["ours_image_steps_per_s"]))
    assert results["gymnasium_robotics_skipped"] == why and "speedup_vs_gymnasium_robotics" not in results
    table = env_bench.print_table({"task": "push", "image_size": 84, "revision": "test", "results": results})
    assert "speed-up" not in table and table.splitlines()[-1] == f"gymnasium-robotics comparison skipped: {why}"


def test_env_bench_measures_the_split_it_is_given_and_refuses_an_unknown_one(monkeypatch, capsys):
    from robo_asym import cli
    from robo_asym.bench import env_bench

    made = []
    real_make = robo_asym.make
    monkeypatch.setattr(robo_asym, "make", lambda *a, **kw: made.append(kw.get("randomization")) or real_make(*a, **kw))
    monkeypatch.setattr(env_bench, "unsupported_reason", lambda: "skipped in this test")
    report = env_bench.run_env_bench(task="reach", image_size=32, seconds=0.05, randomization="heldout-photo")
    assert made == ["heldout-photo", "heldout-photo"] and report["randomization"] == "heldout-photo"
    table = env_bench.print_table(report).splitlines()
    assert "split=heldout-photo" in table[0] and table[1].startswith("ours, heldout-photo randomisation")
    made.clear()
    with pytest.raises(SystemExit, match=r"--randomization: unknown randomisation split 'nope'; valid: \["):
        cli.main(["bench", "env", "--randomization", "nope"])
    assert made == []  # refused before any env was built
