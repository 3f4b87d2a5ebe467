"""Natural hand-written controllers for the classic POMDPs."""

from __future__ import annotations

import numpy as np

from robo_asym.pomdp.fsc import FSC, deterministic_fsc
from robo_asym.pomdp.model import POMDP


def tiger_listen_twice(pomdp: POMDP, tie: str = "listen") -> FSC:
    """Listen twice, then open the door opposite the side heard both times (the majority). On a tie (one left,
    one right) ``tie="listen"`` starts a fresh pair of listens, ``tie="random"`` opens a door at random (a
    stochastic node). Opening resets the tiger and the controller."""
    if tie not in ("listen", "random"):
        raise ValueError(f"tie must be 'listen' or 'random', got {tie!r}")
    tie_node = "start" if tie == "listen" else "tie"
    actions = {"start": "listen", "heard-left": "listen", "heard-right": "listen", "open-right": "open-right",
               "open-left": "open-left"}
    moves = {"start": {"hear-left": "heard-left", "hear-right": "heard-right"},
             "heard-left": {"hear-left": "open-right", "hear-right": tie_node},
             "heard-right": {"hear-right": "open-left", "hear-left": tie_node},
             "open-right": "start", "open-left": "start", "tie": "start"}
    if tie == "random":
        actions["tie"] = "open-left"  # made a 50/50 draw below
    fsc = deterministic_fsc(pomdp, actions, moves, start="start")
    if tie == "listen":
        return fsc
    psi = fsc.psi.copy()
    i = fsc.nodes.index("tie")
    psi[i] = 0.0
    psi[i, [pomdp.index("action", "open-left"), pomdp.index("action", "open-right")]] = 0.5
    return FSC(psi, fsc.eta, fsc.n0, fsc.nodes)


def heaven_hell_priest(pomdp: POMDP) -> FSC:
    """Go left to the priest, back right to the start, up twice to the fork, then the way the priest said."""
    actions = {"to-priest": "left", "back-L": "right", "back-R": "right", "up1-L": "up", "up1-R": "up",
               "up2-L": "up", "up2-R": "up", "turn-L": "left", "turn-R": "right", "end": "up"}
    moves = {"to-priest": {"P:left": "back-L", "P:right": "back-R"}, "back-L": "up1-L", "back-R": "up1-R",
             "up1-L": "up2-L", "up1-R": "up2-R", "up2-L": "turn-L", "up2-R": "turn-R", "turn-L": "end",
             "turn-R": "end", "end": "end"}
    return deterministic_fsc(pomdp, actions, moves, start="to-priest")


def heaven_hell_gamble(pomdp: POMDP, side: str = "left") -> FSC:
    """Skip the priest: up twice to the fork and turn ``side`` (an even gamble)."""
    actions = {"up1": "up", "up2": "up", "turn": side, "end": "up"}
    moves = {"up1": "up2", "up2": "turn", "turn": "end", "end": "end"}
    return deterministic_fsc(pomdp, actions, moves, start="up1")


def tmaze_memory(pomdp: POMDP) -> FSC:
    """Walk east remembering the cue seen on the first step; at the junction turn the cued way."""
    actions = {"start": "east", "east-up": "east", "east-down": "east", "turn-up": "up", "turn-down": "down",
               "end": "east"}
    moves = {"start": {"cue-up": "east-up", "cue-down": "east-down"},
             "east-up": {"junction": "turn-up"}, "east-down": {"junction": "turn-down"},
             "turn-up": "end", "turn-down": "end", "end": "end"}
    return deterministic_fsc(pomdp, actions, moves, start="start")


def crying_baby_feed_when_crying(pomdp: POMDP) -> FSC:
    """The reactive policy of the lectures: ignore the baby, feed it on the step after it is heard crying
    (then ignore again unless it still cries)."""
    actions = {"ignore": "ignore", "feed": "feed"}
    moves = {"ignore": {"crying": "feed", "quiet": "ignore"}, "feed": {"crying": "feed", "quiet": "ignore"}}
    return deterministic_fsc(pomdp, actions, moves, start="ignore")


def uniform_random(pomdp: POMDP) -> FSC:
    """One node, uniformly random actions (a memoryless baseline)."""
    return FSC(np.full((1, pomdp.n_actions), 1.0 / pomdp.n_actions), np.ones((1, pomdp.n_obs, 1)))
