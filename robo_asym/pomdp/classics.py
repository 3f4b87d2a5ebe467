"""Classic small POMDPs written out as arrays: Tiger, crying baby, Heaven-Hell and a T-maze."""

from __future__ import annotations

import numpy as np

from robo_asym.pomdp.model import POMDP


def tiger(accuracy: float = 0.85, gamma: float = 0.95) -> POMDP:
    """Tiger (Kaelbling, Littman & Cassandra 1998).

    States tiger-left / tiger-right; listening costs 1 and hears the tiger's side with probability ``accuracy``;
    opening the tiger's door gives -100, the other +10; opening resets the tiger uniformly (uninformative
    observation).
    """
    states, actions = ("tiger-left", "tiger-right"), ("listen", "open-left", "open-right")
    T = np.zeros((3, 2, 2))
    T[0] = np.eye(2)
    T[1:] = 0.5
    Obs = np.full((3, 2, 2), 0.5)
    Obs[0] = [[accuracy, 1 - accuracy], [1 - accuracy, accuracy]]
    R = np.array([[-1.0, -100.0, 10.0], [-1.0, 10.0, -100.0]])
    return POMDP(T, Obs, R, np.array([0.5, 0.5]), gamma, states, actions, ("hear-left", "hear-right"), name="tiger")


def crying_baby(p_become_hungry: float = 0.1, gamma: float = 0.9) -> POMDP:
    """The crying baby of the classic decision-making lectures (after Kochenderfer 2015, "Decision Making
    under Uncertainty").

    States (hungry, sated); actions (feed, ignore); observations (crying, quiet). Feeding always sates the baby;
    ignoring keeps a hungry baby hungry and makes a sated one hungry with probability ``p_become_hungry``.
    A hungry baby cries with probability 0.8, a sated one with 0.1. Reward -10 while hungry, -5 for feeding.

    The discrepancy: the lecture's belief table (start from the uniform belief, ignore, hear crying) gives
    P(hungry) = 0.9072, P(sated) = 0.0928, which is what a hunger probability of 0.1 gives
    (0.44 / 0.485); the transition table printed alongside it says 0.2, which gives 0.9231 / 0.0769
    (0.48 / 0.52). The default here (0.1) reproduces the table; pass 0.2 for the printed transition table.
    """
    p = p_become_hungry
    T = np.zeros((2, 2, 2))
    T[0] = [[0.0, 1.0], [0.0, 1.0]]  # feed -> sated
    T[1] = [[1.0, 0.0], [p, 1.0 - p]]  # ignore
    Obs = np.zeros((2, 2, 2))
    Obs[:] = [[0.8, 0.2], [0.1, 0.9]]  # crying depends on the (new) hunger only
    R = np.array([[-15.0, -10.0], [-5.0, 0.0]])
    return POMDP(T, Obs, R, np.array([0.5, 0.5]), gamma, ("hungry", "sated"), ("feed", "ignore"),
                 ("crying", "quiet"), name="crying-baby")


# Heaven-Hell layout (positions), with the fork J at the top of a corridor and the priest P off the start:
#      <-- L  J  R -->     (moving left/right at J ends the episode in heaven or hell)
#             C
#         P   S            (start S; the priest P reveals the side of heaven)
_HH_POS = ("S", "C", "J", "P")
_HH_MOVES = {("S", "up"): "C", ("S", "left"): "P", ("P", "right"): "S", ("C", "up"): "J", ("C", "down"): "S",
             ("J", "down"): "C"}


def heaven_hell(gamma: float = 0.9, step_cost: float = 0.0) -> POMDP:
    """Heaven-Hell in the style of Bonet (1998): heaven is left or right of the fork J, unknown to the agent;
    the priest at P, a two-step detour from the start, reveals which. Leaving J left or right ends the episode
    with +1 (heaven) or -1 (hell); each other step costs ``step_cost``; the discount penalises the detour.

    States (position, side) for positions S, C, J, P and sides heaven-left/heaven-right, plus an absorbing,
    reward-free ``done``. Observations: the position (``P:left`` / ``P:right`` at the priest) or ``done``.
    """
    sides = ("heaven-left", "heaven-right")
    states = tuple(f"{p}|{side}" for side in sides for p in _HH_POS) + ("done",)
    actions = ("up", "down", "left", "right")
    obs = ("S", "C", "J", "P:left", "P:right", "done")
    n, done = len(states), len(states) - 1
    T, R = np.zeros((4, n, n)), np.zeros((n, 4))
    Obs = np.zeros((4, n, len(obs)))
    for side in sides:
        for pos in _HH_POS:
            s = states.index(f"{pos}|{side}")
            Obs[:, s, obs.index(f"P:{side[7:]}" if pos == "P" else pos)] = 1.0
            for a, act in enumerate(actions):
                if pos == "J" and act in ("left", "right"):
                    T[a, s, done] = 1.0
                    R[s, a] = 1.0 if act == side[7:] else -1.0
                    continue
                T[a, s, states.index(f"{_HH_MOVES.get((pos, act), pos)}|{side}")] = 1.0
                R[s, a] = -step_cost
    T[:, done, done] = 1.0
    Obs[:, done, obs.index("done")] = 1.0
    b0 = np.zeros(n)
    b0[[states.index("S|heaven-left"), states.index("S|heaven-right")]] = 0.5
    return POMDP(T, Obs, R, b0, gamma, states, actions, obs, name="heaven-hell")


def tmaze(length: int = 4, gamma: float = 0.95, reward: float = 1.0, penalty: float = -1.0) -> POMDP:
    """A T-maze memory task (in the spirit of Bakker 2002): cells 0 (start) .. ``length`` (the junction) along an
    east-west corridor. The cue (up or down) is painted between cells 0 and 1 and seen from both (the first
    observation arrives after the first action, so the agent sees it on its first step east); cells 2 ..
    length - 1 look alike; at the junction turning the cued way ends the episode with ``reward``, the other way
    with ``penalty``. Needs ``length >= 2``.

    States (cell, cue) plus an absorbing ``done``; actions east, west, up, down (up/down away from the junction,
    and walking into the walls, leave the agent in place). Observations cue-up, cue-down, corridor, junction, done.
    """
    if length < 2:
        raise ValueError(f"length must be >= 2, got {length}")
    cues = ("up", "down")
    states = tuple(f"{c}|{cue}" for cue in cues for c in range(length + 1)) + ("done",)
    actions, obs = ("east", "west", "up", "down"), ("cue-up", "cue-down", "corridor", "junction", "done")
    n, done = len(states), len(states) - 1
    T, R, Obs = np.zeros((4, n, n)), np.zeros((n, 4)), np.zeros((4, n, len(obs)))
    for cue in cues:
        for c in range(length + 1):
            s = states.index(f"{c}|{cue}")
            Obs[:, s, obs.index(f"cue-{cue}" if c <= 1 else ("junction" if c == length else "corridor"))] = 1.0
            nxt = {"east": min(c + 1, length), "west": max(c - 1, 0), "up": c, "down": c}
            for a, act in enumerate(actions):
                if c == length and act in cues:
                    T[a, s, done], R[s, a] = 1.0, (reward if act == cue else penalty)
                else:
                    T[a, s, states.index(f"{nxt[act]}|{cue}")] = 1.0
    T[:, done, done] = 1.0
    Obs[:, done, obs.index("done")] = 1.0
    b0 = np.zeros(n)
    b0[[states.index("0|up"), states.index("0|down")]] = 0.5
    return POMDP(T, Obs, R, b0, gamma, states, actions, obs, name=f"tmaze-{length}")
