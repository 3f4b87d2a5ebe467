"""Finite-state controllers (FSCs) and their exact evaluation on a POMDP.

An FSC has nodes n; in node n it draws action a ~ psi[n, a]; after observing o it moves to node n' ~ eta[n, o, n'].
Run on a POMDP it makes a Markov chain over (node, state) pairs, which is solved exactly with one linear solve
(I - gamma P) v = r, giving V[n, s]. From it, for a history h = (a_0, o_1, ..., a_{t-1}, o_t):

* ``V(h, s) = sum_n p(n | h) V[n, s]``: the history-state value (the controller's node is a function of the history
  and of its own coin flips, independent of the state given h, so p(n, s | h) = p(n | h) b_h(s));
* ``V(h) = sum_{n, s} p(n, s | h) V[n, s] = E_{s|h}[V(h, s)]``: the history value (over belief x node);
* ``V(s) = sum_n d(n | s) V[n, s]``: the state value of the same policy, d the discounted occupancy of (n, s)
  from the start (what a critic of s alone, fitted to on-policy returns, estimates);
* ``E_{s|h}[V(s)] = sum_s b_h(s) V(s)``, which in general differs from V(h): see the package docstring.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from robo_asym.pomdp.model import POMDP, _check_stochastic, _frozen


@dataclass(frozen=True)
class FSC:
    """A stochastic finite-state controller: ``psi[n, a]``, ``eta[n, o, n']``, start node ``n0``."""

    psi: np.ndarray
    eta: np.ndarray
    n0: int = 0
    nodes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "psi", _frozen(self.psi))
        object.__setattr__(self, "eta", _frozen(self.eta))
        n = self.psi.shape[0] if self.psi.ndim == 2 else -1
        if self.psi.ndim != 2 or self.eta.ndim != 3 or self.eta.shape[0] != n or self.eta.shape[2] != n:
            raise ValueError(f"psi must be (N, A) and eta (N, O, N); got {self.psi.shape} and {self.eta.shape}")
        _check_stochastic("psi", self.psi)
        _check_stochastic("eta", self.eta)
        if not 0 <= self.n0 < n:
            raise ValueError(f"start node {self.n0} out of range for {n} nodes")
        object.__setattr__(self, "nodes", tuple(self.nodes) or tuple(str(i) for i in range(n)))
        if len(self.nodes) != n:
            raise ValueError(f"{len(self.nodes)} node names for {n} nodes")

    @property
    def n_nodes(self) -> int:
        return self.psi.shape[0]

    def check(self, pomdp: POMDP) -> None:
        """Raise ValueError unless this controller's action and observation counts match ``pomdp``."""
        if self.psi.shape[1] != pomdp.n_actions or self.eta.shape[1] != pomdp.n_obs:
            raise ValueError(f"FSC expects {self.psi.shape[1]} actions and {self.eta.shape[1]} observations; "
                             f"{pomdp.name} has {pomdp.n_actions} and {pomdp.n_obs}")


def deterministic_fsc(pomdp: POMDP, actions: dict[str, str], moves: dict[str, dict[str, str] | str],
                      start: str) -> FSC:
    """A deterministic FSC from names: ``actions[node] = action``; ``moves[node]`` maps observation -> next node,
    or is one node name for every observation (unlisted observations keep the node)."""
    nodes = tuple(actions)
    psi = np.zeros((len(nodes), pomdp.n_actions))
    eta = np.zeros((len(nodes), pomdp.n_obs, len(nodes)))
    for i, node in enumerate(nodes):
        psi[i, pomdp.index("action", actions[node])] = 1.0
        nxt = moves.get(node, node)
        for o, obs in enumerate(pomdp.observations):
            target = nxt if isinstance(nxt, str) else nxt.get(obs, node)
            eta[i, o, nodes.index(target)] = 1.0
    return FSC(psi, eta, nodes.index(start), nodes)


def chain(pomdp: POMDP, fsc: FSC) -> tuple[np.ndarray, np.ndarray]:
    """The (node, state) Markov chain: P[n, s, n', s'] and the expected reward r[n, s]."""
    fsc.check(pomdp)
    P = np.einsum("na,ast,ato,nom->nsmt", fsc.psi, pomdp.T, pomdp.O, fsc.eta)
    r = fsc.psi @ pomdp.R.T  # r[n, s] = sum_a psi[n, a] R[s, a]
    return P, r


def node_state_values(pomdp: POMDP, fsc: FSC) -> np.ndarray:
    """V[n, s], the exact value of running the controller from node n in state s: (I - gamma P) v = r."""
    P, r = chain(pomdp, fsc)
    k = fsc.n_nodes * pomdp.n_states
    v = np.linalg.solve(np.eye(k) - pomdp.gamma * P.reshape(k, k), r.reshape(k))
    return v.reshape(fsc.n_nodes, pomdp.n_states)


def occupancy(pomdp: POMDP, fsc: FSC, discount: float | None = None) -> np.ndarray:
    """Discounted occupancy d[n, s] = sum_t discount^t P(n_t = n, s_t = s) from (n0, b0); discount defaults to gamma."""
    P, _ = chain(pomdp, fsc)
    k = fsc.n_nodes * pomdp.n_states
    mu0 = np.zeros((fsc.n_nodes, pomdp.n_states))
    mu0[fsc.n0] = pomdp.b0
    g = pomdp.gamma if discount is None else discount
    d = np.linalg.solve(np.eye(k) - g * P.reshape(k, k).T, mu0.reshape(k))
    return d.reshape(fsc.n_nodes, pomdp.n_states)


def state_values(pomdp: POMDP, fsc: FSC, discount: float | None = None) -> np.ndarray:
    """V(s) = sum_n d(n | s) V[n, s] with d the occupancy above: the value a state-only critic sees (NaN for states
    the policy never visits)."""
    d, V = occupancy(pomdp, fsc, discount), node_state_values(pomdp, fsc)
    mass = d.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(mass > 1e-300, (d * V).sum(axis=0) / mass, np.nan)


def joint_filter(pomdp: POMDP, fsc: FSC, history: Sequence[tuple[int | str, int | str]]) -> np.ndarray:
    """p(n, s | h) after the history [(a_0, o_1), ...], the actions weighted by the controller's psi.
    Raises ValueError for a history the controller and the POMDP cannot produce."""
    fsc.check(pomdp)
    alpha = np.zeros((fsc.n_nodes, pomdp.n_states))
    alpha[fsc.n0] = pomdp.b0
    for t, (a, o) in enumerate(history):
        a, o = pomdp.index("action", a), pomdp.index("obs", o)
        pred = (alpha * fsc.psi[:, a:a + 1]) @ pomdp.T[a] * pomdp.O[a, :, o]  # [n, s']
        alpha = np.einsum("nt,nm->mt", pred, fsc.eta[:, o, :])
        z = alpha.sum()
        if z <= 0.0:
            raise ValueError(f"history step {t} ({pomdp.actions[a]!r}, {pomdp.observations[o]!r}) has probability 0")
        alpha = alpha / z
    return alpha


@dataclass(frozen=True)
class HistoryValues:
    """The four values at one history: V(h), V(h, s) per state, V(s) per state, E_{s|h}[V(s)]; with b_h, p(n|h)."""

    v_h: float
    v_hs: np.ndarray
    v_s: np.ndarray
    e_v_s: float
    belief: np.ndarray
    node_probs: np.ndarray


def evaluate_history(pomdp: POMDP, fsc: FSC, history: Sequence[tuple[int | str, int | str]] = (),
                     discount: float | None = None) -> HistoryValues:
    """All four values at a history (default: the empty history)."""
    V = node_state_values(pomdp, fsc)
    alpha = joint_filter(pomdp, fsc, history)
    b, pn = alpha.sum(axis=0), alpha.sum(axis=1)
    v_s = state_values(pomdp, fsc, discount)
    support = b > 0
    e_v_s = float(b[support] @ v_s[support])
    return HistoryValues(float((alpha * V).sum()), pn @ V, v_s, e_v_s, b, pn)


def history_bellman_residual(pomdp: POMDP, fsc: FSC, history: Sequence[tuple[int | str, int | str]]) -> float:
    """|V(h) - sum_a pi(a|h) [R(b_h, a) + gamma sum_o P(o | h, a) V(h a o)]|, recursing one step on histories only
    (no use of the chain): zero for the exact value."""
    alpha = joint_filter(pomdp, fsc, history)
    V = node_state_values(pomdp, fsc)
    pi = alpha.sum(axis=1) @ fsc.psi
    b = alpha.sum(axis=0)
    backup = 0.0
    for a in np.flatnonzero(pi > 0):
        lik = (alpha * fsc.psi[:, a:a + 1]).sum(axis=0) @ pomdp.T[a] @ pomdp.O[a] / pi[a]  # P(o | h, a)
        nxt = sum(lik[o] * float((joint_filter(pomdp, fsc, [*history, (int(a), int(o))]) * V).sum())
                  for o in np.flatnonzero(lik > 0))
        backup += pi[a] * (b @ pomdp.R[:, a] + pomdp.gamma * nxt)
    return abs(float((alpha * V).sum()) - backup)
