"""The exact POMDP bench's tables (not a test): V(h) against E_{s|h}[V(s)] for hand-written controllers
on Tiger, Heaven-Hell, the T-maze and the crying baby, and the crying baby's belief table under both
hunger probabilities.

V(h) is the controller's value at a history; E_{s|h}[V(s)] is what a state-only critic fitted to the
same controller's returns predicts there (its value per state, averaged over the belief). They agree
only where the state says all the history does.

    .venv/bin/python eval/pomdp_values.py [--json eval/results/pomdp_values.json]
"""

from __future__ import annotations

import argparse

from robo_asym import pomdp as P
from robo_asym.io import atomic_write_json, git_revision, machine_info

CASES = [
    ("Tiger (gamma 0.95)", "listen twice, open opposite the majority, listen again on a tie",
     lambda: P.tiger(), P.tiger_listen_twice,
     [("start", ()), ("heard left, left", [("listen", "hear-left")] * 2),
      ("heard left, right", [("listen", "hear-left"), ("listen", "hear-right")])]),
    ("Heaven-Hell (gamma 0.9)", "priest, back, up, up, the revealed side",
     lambda: P.heaven_hell(gamma=0.9), P.heaven_hell_priest,
     [("start", ()), ("after the priest, back at the start", [("left", "P:left"), ("right", "S")])]),
    ("T-maze (length 4)", "cue-remembering controller", lambda: P.tmaze(), P.tmaze_memory, [("start", ())]),
    ("Crying baby (gamma 0.9, hunger 0.1)", "feed on the step after crying is heard",
     lambda: P.crying_baby(0.1), P.crying_baby_feed_when_crying,
     [("start", ()), ("ignored, crying", [("ignore", "crying")]), ("ignored, quiet", [("ignore", "quiet")]),
      ("ignored, crying; fed, quiet", [("ignore", "crying"), ("feed", "quiet")])]),
]


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--json", default="eval/results/pomdp_values.json")
    args = p.parse_args()
    rows = []
    print("| task, controller | history h | V(h) | E_{s\\|h}[V(s)] | V(h) - E_{s\\|h}[V(s)] |\n|---|---|---|---|---|")
    for task, controller, make, fsc_of, histories in CASES:
        pomdp = make()
        fsc = fsc_of(pomdp)
        for i, (name, history) in enumerate(histories):
            r = P.evaluate_history(pomdp, fsc, history)
            rows.append(dict(task=task, controller=controller, history=name, v_h=r.v_h, e_v_s=r.e_v_s,
                             belief=r.belief.tolist()))
            label = f"{task}, {controller}" if i == 0 else ""
            print(f"| {label} | {name} | {r.v_h:.4f} | {r.e_v_s:.4f} | {r.v_h - r.e_v_s:+.4f} |")
    beliefs = []
    print("\nCrying baby, uniform start, ignore, crying heard:")
    print("| hunger probability | P(hungry) | P(sated) |\n|---|---|---|")
    for hunger in (0.1, 0.2):
        cb = P.crying_baby(hunger)
        b = P.belief_filter(cb, [("ignore", "crying")])[-1]
        beliefs.append(dict(p_become_hungry=hunger, hungry=float(b[0]), sated=float(b[1])))
        print(f"| {hunger} | {b[0]:.4f} | {b[1]:.4f} |")
    atomic_write_json(args.json, dict(benchmark="pomdp_values", rows=rows, crying_baby_beliefs=beliefs,
                                      revision=git_revision(), machine=machine_info()))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
