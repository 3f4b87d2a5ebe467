"""Exact POMDP module: belief filter, classic models, FSC evaluation and the state-critic bias."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

from robo_asym import pomdp as P

TIGER_HISTORIES = [
    (),
    [("listen", "hear-left")],
    [("listen", "hear-left")] * 2,
    [("listen", "hear-left"), ("listen", "hear-right")],
    [("listen", "hear-right")] * 2 + [("open-left", "hear-left"), ("listen", "hear-right")],
]
HH_HISTORIES = [(), [("left", "P:left")], [("left", "P:right"), ("right", "S")], [("left", "P:left"), ("right", "S"),
                                                                                    ("up", "C"), ("up", "J")]]


# ---------------------------------------------------------------- belief filter


def test_tiger_beliefs_by_hand():
    t = P.tiger()
    b = P.belief_filter(t, [("listen", "hear-left")] * 2)
    np.testing.assert_allclose(b[1], [0.85, 0.15], atol=1e-12)
    np.testing.assert_allclose(b[2], [0.7225 / 0.745, 0.0225 / 0.745], atol=1e-12)
    np.testing.assert_allclose(np.round(b[2], 4), [0.9698, 0.0302])
    # opening resets the tiger: the belief is uniform whatever was heard before
    np.testing.assert_allclose(P.belief_update(t, b[2], "open-right", "hear-left"), [0.5, 0.5], atol=1e-12)
    np.testing.assert_allclose(P.belief_update(t, b[2], 0, 1), [0.85, 0.15], atol=1e-12)  # indices work too


def test_tmaze_beliefs_track_the_cue():
    m = P.tmaze(length=3)
    b = P.belief_filter(m, [("east", "cue-down"), ("east", "corridor"), ("east", "junction")])
    assert b[-1][m.states.index("3|down")] == pytest.approx(1.0)
    b = P.belief_filter(m, [("west", "cue-up")])  # bump the wall, stay at the start and see the cue
    assert b[-1][m.states.index("0|up")] == pytest.approx(1.0)


def test_impossible_observation_raises():
    hh = P.heaven_hell()
    with pytest.raises(ValueError, match="probability 0"):
        P.belief_update(hh, hh.b0, "up", "J")  # one step up from the start is the corridor, not the fork
    with pytest.raises(ValueError, match="unknown obs"):
        P.belief_update(hh, hh.b0, "up", "nowhere")


# ---------------------------------------------------------------- crying baby


def test_crying_baby_lecture_table_uses_hunger_probability_0_1():
    # lecture setup: uniform start, ignore the baby, it cries -> P(hungry) 0.9072, P(sated) 0.0928
    cb = P.crying_baby(p_become_hungry=0.1)
    b1 = P.belief_filter(cb, [("ignore", "crying")])[1]
    np.testing.assert_allclose(b1, [0.44 / 0.485, 0.045 / 0.485], atol=1e-12)
    np.testing.assert_allclose(np.round(b1, 4), [0.9072, 0.0928])
    np.testing.assert_array_equal(P.crying_baby().T, cb.T)  # 0.1 is the default


def test_crying_baby_printed_transition_table_0_2():
    cb = P.crying_baby(p_become_hungry=0.2)
    b1 = P.belief_filter(cb, [("ignore", "crying")])[1]
    np.testing.assert_allclose(b1, [0.48 / 0.52, 0.04 / 0.52], atol=1e-12)
    np.testing.assert_allclose(np.round(b1, 4), [0.9231, 0.0769])


def test_crying_baby_feeding_sates():
    cb = P.crying_baby()
    np.testing.assert_allclose(P.belief_update(cb, [0.9, 0.1], "feed", "quiet"), [0.0, 1.0])
    np.testing.assert_allclose(cb.R, [[-15.0, -10.0], [-5.0, 0.0]])


# ---------------------------------------------------------------- exact evaluation


@pytest.mark.parametrize("tie", ["listen", "random"])
def test_tiger_identity_and_bellman(tie):
    t = P.tiger()
    fsc = P.tiger_listen_twice(t, tie=tie)
    for h in TIGER_HISTORIES:
        r = P.evaluate_history(t, fsc, h)
        assert abs(r.v_h - r.belief @ r.v_hs) < 1e-10  # V(h) = E_{s|h}[V(h, s)]
        np.testing.assert_allclose(r.belief, P.belief_filter(t, h)[-1], atol=1e-12)
        assert P.history_bellman_residual(t, fsc, h) < 1e-10


def test_tiger_state_critic_cannot_see_the_history():
    t = P.tiger()
    fsc = P.tiger_listen_twice(t)
    rows = [P.evaluate_history(t, fsc, h) for h in TIGER_HISTORIES[:4]]
    v_s = rows[0].v_s
    assert v_s[0] == pytest.approx(v_s[1], abs=1e-10)  # symmetric: the same for both tiger positions
    e_v_s = [r.e_v_s for r in rows]
    v_h = [r.v_h for r in rows]
    assert max(e_v_s) - min(e_v_s) < 1e-10  # so E_{s|h}[V(s)] is one number for every history ...
    assert max(v_h) - min(v_h) > 5.0  # ... while V(h) depends on what was heard
    assert all(abs(a - b) > 0.1 for a, b in zip(v_h, e_v_s))
    assert rows[0].v_h == pytest.approx(19.3714, abs=1e-4) and rows[0].e_v_s == pytest.approx(21.5859, abs=1e-4)


def test_heaven_hell_priest_values_by_hand():
    hh = P.heaven_hell(gamma=0.9)
    g = hh.gamma
    fsc = P.heaven_hell_priest(hh)
    for h in HH_HISTORIES:
        r = P.evaluate_history(hh, fsc, h)
        assert abs(r.v_h - r.belief @ r.v_hs) < 1e-10
        assert P.history_bellman_residual(hh, fsc, h) < 1e-10
        assert r.v_h == pytest.approx(g ** (4 - len(h)), abs=1e-12)  # heaven reached on step 5
    r0 = P.evaluate_history(hh, fsc)
    # the start cell is visited at t=0 (value g^4) and again at t=2 after the priest (value g^2), occupancy 1 : g^2
    assert r0.v_s[hh.states.index("S|heaven-left")] == pytest.approx(2 * g**4 / (1 + g**2), abs=1e-12)
    assert r0.e_v_s - r0.v_h > 0.05  # the state critic credits the uninformed start with the informed return


def test_heaven_hell_gamble_state_values_know_the_side():
    hh = P.heaven_hell()
    r = P.evaluate_history(hh, P.heaven_hell_gamble(hh, "left"))
    assert r.v_h == pytest.approx(0.0, abs=1e-12)
    assert r.v_s[hh.states.index("S|heaven-left")] == pytest.approx(hh.gamma**2)
    assert r.v_s[hh.states.index("S|heaven-right")] == pytest.approx(-hh.gamma**2)
    assert np.isnan(r.v_s[hh.states.index("P|heaven-left")])  # never visited


def test_tmaze_memory_controller_value():
    m = P.tmaze(length=4, gamma=0.95)
    fsc = P.tmaze_memory(m)
    r = P.evaluate_history(m, fsc)
    assert r.v_h == pytest.approx(0.95**4, abs=1e-12)
    assert P.evaluate_history(m, P.uniform_random(m)).v_h < r.v_h - 0.3


def test_joint_filter_factorises_and_node_values_solve_the_chain():
    t = P.tiger()
    fsc = P.tiger_listen_twice(t, tie="random")
    h = [("listen", "hear-left"), ("listen", "hear-right"), ("open-left", "hear-left")]
    alpha = P.joint_filter(t, fsc, h)
    np.testing.assert_allclose(alpha, np.outer(alpha.sum(1), alpha.sum(0)), atol=1e-12)
    V = P.node_state_values(t, fsc)
    Pm, r = P.chain(t, fsc)
    np.testing.assert_allclose(V, r + t.gamma * np.einsum("nsmt,mt->ns", Pm, V), atol=1e-10)
    with pytest.raises(ValueError, match="probability 0"):  # this controller never opens after one listen
        P.joint_filter(t, fsc, [("listen", "hear-left"), ("open-left", "hear-left")])


def test_simulated_rollouts_match_exact_value(rng):
    hh = P.heaven_hell()
    fsc = P.heaven_hell_priest(hh)
    returns = []
    for _ in range(200):
        s, n, ret = int(rng.choice(hh.n_states, p=hh.b0)), fsc.n0, 0.0
        for t in range(8):
            a = int(rng.choice(hh.n_actions, p=fsc.psi[n]))
            s, o, rew = hh.sample(rng, s, a)
            ret += hh.gamma**t * rew
            n = int(rng.choice(fsc.n_nodes, p=fsc.eta[n, o]))
        returns.append(ret)
    assert np.mean(returns) == pytest.approx(P.evaluate_history(hh, fsc).v_h, abs=1e-12)  # deterministic here


# ---------------------------------------------------------------- validation


def _tiger_arrays():
    t = P.tiger()
    return dict(T=t.T.copy(), O=t.O.copy(), R=t.R.copy(), b0=t.b0.copy(), gamma=t.gamma, states=t.states,
                actions=t.actions, observations=t.observations)


@pytest.mark.parametrize("change, match", [
    (lambda d: d["T"].__setitem__((0, 0, 0), 0.5), "T rows must sum to 1"),
    (lambda d: d["O"].__setitem__((0, 0), [1.2, -0.2]), "O has negative"),
    (lambda d: d.__setitem__("b0", np.array([0.5, 0.6])), "b0 must sum to 1"),
    (lambda d: d.__setitem__("R", np.zeros((3, 2))), "R has shape"),
    (lambda d: d.__setitem__("O", np.full((3, 2, 3), 1 / 3)), r"O has shape \(3, 2, 3\)"),
    (lambda d: d.__setitem__("gamma", 1.0), "gamma"),
    (lambda d: d.__setitem__("states", ("x", "x")), "unique"),
    (lambda d: d["R"].__setitem__((0, 0), np.nan), "R has non-finite"),
])
def test_pomdp_validation(change, match):
    d = _tiger_arrays()
    P.POMDP(**d)  # the unchanged arrays are valid
    change(d)
    with pytest.raises(ValueError, match=match):
        P.POMDP(**d)


def test_pomdp_arrays_are_read_only():
    t = P.tiger()
    with pytest.raises(ValueError):
        t.T[0, 0, 0] = 0.0


def test_fsc_validation():
    t = P.tiger()
    with pytest.raises(ValueError, match="psi rows"):
        P.FSC(np.array([[0.5, 0.4, 0.0]]), np.ones((1, 2, 1)))
    with pytest.raises(ValueError, match="eta"):
        P.FSC(np.array([[1.0, 0.0, 0.0]]), np.ones((2, 2, 1)))
    with pytest.raises(ValueError, match="start node"):
        P.FSC(np.array([[1.0, 0.0, 0.0]]), np.ones((1, 2, 1)), n0=1)
    with pytest.raises(ValueError, match="actions"):
        P.node_state_values(P.heaven_hell(), P.tiger_listen_twice(t))
    with pytest.raises(ValueError, match="tie"):
        P.tiger_listen_twice(t, tie="guess")


def test_package_imports_numpy_only():
    allowed = {"numpy", "__future__", "dataclasses", "collections", "robo_asym"}
    for path in Path(P.__file__).parent.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import | ast.ImportFrom):
                names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
                for name in names:
                    assert name.split(".")[0] in allowed, f"{path.name} imports {name}"
                    if name.startswith("robo_asym"):
                        assert name.startswith("robo_asym.pomdp"), f"{path.name} imports {name}"


def test_crying_baby_feed_when_crying_identity_and_the_state_critics_error():
    cb = P.crying_baby(0.1)
    fsc = P.crying_baby_feed_when_crying(cb)
    histories = [(), [("ignore", "crying")], [("ignore", "quiet")], [("ignore", "crying"), ("feed", "quiet")]]
    rows = [P.evaluate_history(cb, fsc, h) for h in histories]
    for h, r in zip(histories, rows):
        assert abs(r.v_h - r.belief @ r.v_hs) < 1e-10
        assert P.history_bellman_residual(cb, fsc, h) < 1e-10
    assert rows[1].belief == pytest.approx([0.9072, 0.0928], abs=1e-4)  # the lecture's table
    assert rows[3].belief == pytest.approx([0.0, 1.0])  # fed: sated for sure ...
    # ... and still V(h) != V(sated): the state value averages over the controller's nodes (fed or not)
    assert abs(rows[3].v_h - rows[3].e_v_s) > 0.3
    assert rows[1].v_h - rows[1].e_v_s > 2.0  # crying heard: the controller feeds next; V(hungry) does not know it
    with pytest.raises(ValueError, match="probability 0"):
        P.evaluate_history(cb, fsc, [("feed", "crying")])  # the controller ignores first
