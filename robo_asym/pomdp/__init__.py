"""Exact small POMDPs: arrays, the belief filter, finite-state controllers and their exact values.

numpy only: this subpackage imports nothing from torch, MuJoCo or the rest of robo_asym.

Why the state critic is biased
------------------------------
Asymmetric actor-critic trains the critic on the simulator's state. For a policy that acts on the history h
(here a finite-state controller, whose node is a function of h), three critics can be defined:

* V(h) = E[G | h], the history value: what the actor's policy gradient needs;
* V(h, s) = E[G | h, s], the history-state value;
* V(s) = E[G | s], the state value, averaging over all the histories h' with which the policy reaches s.

The history-state critic is unbiased: the tower rule gives V(h) = E_{s|h}[V(h, s)] exactly (tested to 1e-10).
The state critic is not: E_{s|h}[V(s)] = sum_s b_h(s) sum_{h'} p(h' | s) V(h', s) replaces the agent's own
history h by the other histories h' that reach s, and those carry information h does not have (or lack
information h has). In Tiger, V(s) is the same for both tiger positions by symmetry, so E_{s|h}[V(s)] is one
number for every history, while V(h) depends on what has been heard; in Heaven-Hell the start cell is also
visited after the priest has spoken, so V(start) credits the uninformed agent with the informed agent's
return. A policy gradient with such a baseline or advantage follows a wrong gradient
(Baisero & Amato 2022, "Unbiased Asymmetric Reinforcement Learning under Partial Observability").

Here V(s) is made concrete as sum_n d(n | s) V[n, s], with d the discounted occupancy of (controller node,
state) from the start: the value a state-only critic fitted to on-policy returns estimates.

Models: :func:`tiger` (Kaelbling, Littman & Cassandra 1998), :func:`crying_baby`, :func:`heaven_hell`
(Bonet 1998 style), :func:`tmaze`. Evaluation: :func:`evaluate_history`, :func:`node_state_values`
(one linear solve (I - gamma P) v = r over the node x state chain).
"""

from robo_asym.pomdp.classics import crying_baby, heaven_hell, tiger, tmaze
from robo_asym.pomdp.controllers import (
    crying_baby_feed_when_crying,
    heaven_hell_gamble,
    heaven_hell_priest,
    tiger_listen_twice,
    tmaze_memory,
    uniform_random,
)
from robo_asym.pomdp.fsc import (
    FSC,
    HistoryValues,
    chain,
    deterministic_fsc,
    evaluate_history,
    history_bellman_residual,
    joint_filter,
    node_state_values,
    occupancy,
    state_values,
)
from robo_asym.pomdp.model import POMDP, belief_filter, belief_update, obs_likelihood

__all__ = [
    "FSC", "POMDP", "HistoryValues", "belief_filter", "belief_update", "chain", "crying_baby",
    "crying_baby_feed_when_crying", "deterministic_fsc",
    "evaluate_history", "heaven_hell", "heaven_hell_gamble", "heaven_hell_priest", "history_bellman_residual",
    "joint_filter", "node_state_values", "obs_likelihood", "occupancy", "state_values", "tiger",
    "tiger_listen_twice", "tmaze", "tmaze_memory", "uniform_random",
]
