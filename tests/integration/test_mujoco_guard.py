"""Guard against a MuJoCo upgrade breaking the env silently; runs on whichever MuJoCo is installed.

MuJoCo 4.0 made ``mj_setConst`` recompute the relative pose of welds the compiler had derived from
``qpos0``. The dynamics group calls ``mj_setConst`` after every mass change, which then put the mocap
weld's 1.6 m compile-time offset back in place of the env's zero offset: the env built, rendered and
stepped, but the gripper chased an unreachable target and the scripted experts failed (0 of 6 pushes on
the ``train`` split). These tests fail on that code under MuJoCo 4 and pass on 3.11 and 4.x with the fix
(:func:`robo_asym.envs.fetch.pin_mocap_welds`).
"""

import mujoco
import numpy as np
import pytest

import robo_asym
from robo_asym.experts import scripted

#: (split, seeds): a few seeded episodes per task, dynamics randomisation on (both splits randomise it).
EPISODES = {"train": range(2000, 2005), "heldout": range(2000, 2004)}
#: Failures allowed per (task, split). A push is chaotic once the fingers touch the block: the same
#: episode's block ends ~9 cm apart between MuJoCo releases (3.11 vs 3.12 or 4.1), and one push-train
#: episode misses on 3.12.0 that way. The broken weld failed (nearly) every episode.
ALLOWED_FAILURES = 1
DYNAMICS_ONLY = {"groups": {"dynamics": {"object_mass": [0.3, 0.4], "friction": [0.0, 0.4], "damping": [0.0, 0.3],
                                         "action_gain": [0.05, 0.1]}}}
IDENTITY_WELD = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])  # anchor, relpos, relquat


def _episode(env, expert, seed: int) -> tuple[float, float]:
    obs, info = env.reset(seed=seed)
    assert info["domain"]["strength/dynamics"] > 0
    expert.reset()
    for _ in range(env.unwrapped.task.max_episode_steps):
        obs, _, _, _, info = env.step(expert.act(obs))
    distance = float(np.linalg.norm(obs["achieved_goal"].astype(np.float64) - obs["desired_goal"]))
    return info["is_success"], distance


@pytest.mark.parametrize("split", sorted(EPISODES))
@pytest.mark.parametrize("task", ["reach", "push", "pick_and_place"])
def test_scripted_experts_succeed_with_dynamics_randomised(task, split):
    env = robo_asym.make(task, randomization=split, obs_mode="state")
    expert = scripted(task)
    results = {seed: _episode(env, expert, seed) for seed in EPISODES[split]}
    failed = {s: f"{d * 100:.1f} cm from the goal" for s, (ok, d) in results.items() if not ok}
    assert len(failed) <= ALLOWED_FAILURES, (
        f"{task} expert on {split!r} with MuJoCo {mujoco.__version__}: {len(failed)} of {len(results)} episodes "
        f"failed {failed}"
    )


def test_mocap_weld_keeps_zero_offset_through_set_const():
    env = robo_asym.make("push", randomization=DYNAMICS_ONLY, obs_mode="state")
    m = env.unwrapped.model
    for seed in range(3):
        obs, _ = env.reset(seed=seed)  # the dynamics group ran mj_setConst (mass change)
        np.testing.assert_array_equal(m.eq_data[0, :10], IDENTITY_WELD)
        start = obs["proprio"][:3].copy()
        for _ in range(5):
            obs, *_ = env.step(np.zeros(4))
        # With the compile-time offset back, the gripper moves ~0.4 m towards it within these steps.
        assert np.linalg.norm(obs["proprio"][:3] - start) < 0.01


def test_pinned_weld_survives_a_bare_set_const():
    from robo_asym.envs.fetch import pin_mocap_welds
    from robo_asym.scenes import build_model

    m = build_model(has_object=True, gripper_actuated=True)
    pin_mocap_welds(m)
    pinned = m.eq_data.copy()
    mujoco.mj_setConst(m, mujoco.MjData(m))
    np.testing.assert_array_equal(m.eq_data, pinned)


def test_dynamics_restore_is_exact_including_the_weld():
    env = robo_asym.make("pick_and_place", randomization=DYNAMICS_ONLY, obs_mode="state")
    u = env.unwrapped
    env.reset(seed=0)
    u.modder.restore()
    pinned = u.model.eq_data.copy()
    np.testing.assert_array_equal(pinned[0, :10], IDENTITY_WELD)
    for seed in range(3):
        env.reset(seed=seed)
        assert u.modder.groups["dynamics"]._mass_dirty
        u.modder.restore()
        assert u.modder.changed_fields() == []
        np.testing.assert_array_equal(u.model.eq_data, pinned)


def test_set_const_rewriting_eq_data_is_loud(monkeypatch):
    env = robo_asym.make("push", randomization=DYNAMICS_ONLY, obs_mode="state")
    real = mujoco.mj_setConst

    def rewrites_the_weld(model, data):  # what MuJoCo 4 did to a weld still marked as derived
        real(model, data)
        model.eq_data[0, 3:6] = [1.4, 0.26, 0.79]

    monkeypatch.setattr(mujoco, "mj_setConst", rewrites_the_weld)
    message = r"mj_setConst \(MuJoCo .*\) rewrote eq_data of equality constraint\(s\) \[0\] after a mass change"
    with pytest.raises(RuntimeError, match=message):
        env.reset(seed=0)
    np.testing.assert_array_equal(env.unwrapped.model.eq_data[0, :10], IDENTITY_WELD)  # put back before raising


def test_mass_randomisation_reaches_the_dynamics():
    """A free block's acceleration under a known force follows the randomised mass (mj_setConst ran)."""
    env = robo_asym.make("push", randomization=DYNAMICS_ONLY, obs_mode="state")
    u = env.unwrapped
    m, d, b = u.model, u.data, u.modder.groups["dynamics"].object_body
    dof, qpos = m.body_dofadr[b], m.jnt_qposadr[m.body_jntadr[b]]
    for seed in range(2):
        env.reset(seed=seed)
        d.qpos[qpos + 2] += 0.3  # lift it clear of the table: no contact
        d.xfrc_applied[b] = [10.0, 0.0, 0.0, 0.0, 0.0, 0.1]
        mujoco.mj_forward(m, d)
        assert d.qacc[dof] == pytest.approx(10.0 / m.body_mass[b], rel=1e-6)
        assert d.qacc[dof + 5] == pytest.approx(0.1 / m.body_inertia[b][2], rel=1e-6)
        d.xfrc_applied[b] = 0.0
    assert m.body_mass[b] != u.modder.defaults["body_mass"][b]


@pytest.mark.parametrize(("mujoco_version", "gym_robotics_version", "refused"), [
    ("3.11.0", "1.4.2", False), ("3.12.0", "1.4.2", True), ("4.1.0", "1.4.2", True), ("4.1.0", "1.4.3", False),
])
def test_gymnasium_robotics_guard(mujoco_version, gym_robotics_version, refused):
    from robo_asym.bench.gym_robotics_rate import unsupported_reason

    reason = unsupported_reason(mujoco_version, gym_robotics_version)
    assert (reason is not None) is refused
    if refused:
        assert reason.startswith(f"gymnasium-robotics {gym_robotics_version} cannot build its Fetch envs on mujoco "
                                 f"{mujoco_version} (>= 3.12") and "\n" not in reason


def test_gymnasium_robotics_scripts_refuse_in_one_line_where_they_cannot_run():
    import subprocess
    import sys
    from pathlib import Path

    from robo_asym.bench import gym_robotics_rate
    from robo_asym.bench.gym_robotics_rate import unsupported_reason

    if unsupported_reason() is None:
        pytest.skip(f"gymnasium-robotics runs on mujoco {mujoco.__version__}; the refusal is for >= 3.12")
    root = Path(__file__).resolve().parents[2]
    for name, cmd in [
        ("gym_robotics_rate", [gym_robotics_rate.__file__, "push", "32", "0.1", "0"]),
        ("oracle_on_gym_robotics", [str(root / "eval" / "oracle_on_gym_robotics.py"), "--out", "/nonexistent/run"]),
    ]:
        out = subprocess.run([sys.executable, *cmd], capture_output=True, text=True, timeout=120)
        assert out.returncode == 1, out.stderr
        assert out.stderr.strip().splitlines()[-1] == f"{name}: {unsupported_reason()}"
