"""Figures: labels made from run configs, Wilson intervals, zero-success runs, the labelled contact sheet."""

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from robo_asym.evaluation import wilson_interval
from robo_asym.evaluation.core import t_interval
from robo_asym.evaluation.report import (
    bar_chart,
    mean_band_chart,
    recipe_label,
    run_label,
    sweep_chart,
    wilson_band,
)

ROOT = Path(__file__).resolve().parents[2]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _script(name: str):
    """An eval/ script as a module (eval/ is not a package)."""
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, ROOT / "eval" / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name]


def _config(critic="state", seed=1, demos=100, bc=8.0, q_filter=True, episodes=20) -> dict:
    return {"task": "push", "seed": seed, "demo_episodes": demos, "eval_episodes": episodes,
            "agent": {"critic": critic, "actor": "recurrent", "bc_weight": bc, "bc_q_filter": q_filter}}


def _result(k: int, n: int) -> dict:
    return {"success_rate": k / n, "ci95": list(wilson_interval(k, n)), "episodes": n, "successes": k,
            "mean_final_distance": 0.1, "seed": 7}


def _is_png(path: Path) -> bool:
    return path.is_file() and path.read_bytes()[:8] == PNG_MAGIC


def test_run_label_names_critic_recipe_and_seed():
    assert run_label(_config()) == "state critic, demos100 bc8, seed 1"
    no_filter = _config(critic="history-state", q_filter=False)
    assert run_label(no_filter) == "history-state critic, demos100 bc8 nofilter, seed 1"
    assert run_label(_config(demos=0, bc=0.0, seed=0)) == "state critic, no demos, seed 0"
    assert run_label(_config(), actor=True) == "state critic, recurrent actor, demos100 bc8, seed 1"
    assert recipe_label({"env": {"task": "push"}, "agent": {}}) == "no demos"
    views = {"aug_rotate_deg": 5.0, "aug_zoom": 0.08, "aug_tilt_deg": 6.0, "aug_colour_jitter": 0.4, "aug_pad": 8}
    assert recipe_label({"agent": views, "init_actor": "runs/push-student"}) == \
        "rot5 zoom0.08 tilt6 jitter0.4 pad8 from push-student"
    assert recipe_label({"agent": {}, "init_actor": "runs/s", "critic_warmup_updates": 5000}) == \
        "from s critic warm-up 5000"
    assert recipe_label({"agent": {**views, "augment": False}}) == "no demos"  # settings that do nothing
    assert recipe_label({"agent": {"encoder_head": "spatial-softmax"}}) == "ssm"
    assert recipe_label({"agent": {}, "init_encoder": "runs/probe/encoder_train.pt"}) == \
        "encoder from encoder_train.pt"
    assert recipe_label({"agent": {"encoder_head": "flatten"}}) == "no demos"


def test_wilson_band_is_the_wilson_interval_of_each_point():
    lo, hi = wilson_band([0.0, 0.45], 20)
    assert (lo[0], hi[0]) == pytest.approx(wilson_interval(0, 20)) and hi[0] > 0.1
    assert (lo[1], hi[1]) == pytest.approx(wilson_interval(9, 20))


def test_bar_chart_zero_success_has_values_title_splits_and_legend(tmp_path):
    runs = {"run": {"train": _result(0, 4), "none": _result(0, 4)}, "expert:push": {"train": _result(3, 4)}}
    texts = bar_chart(runs, tmp_path / "eval.png")
    assert _is_png(tmp_path / "eval.png")
    assert texts["xticklabels"] == ["none", "train"] and texts["legend"] == ["run", "expert:push"]
    assert texts["values"].count("0.00") == 2 and "0.75" in texts["values"]
    assert texts["zero_markers"] == 2  # each zero-height bar is drawn as a line along the axis, not whiskers only
    assert texts["ylabel"] == "success rate (fraction of episodes)" and "Wilson" in texts["title"]
    assert texts["title"].startswith("Evaluation: success rate per split")
    assert "4 episodes" in texts["title"] and "seed 7" in texts["title"]
    titled = bar_chart(runs, tmp_path / "t.png", title="Evaluation (seed 0, 4 episodes per split)")
    assert titled["title"].startswith("Evaluation (seed 0, 4 episodes per split)")
    assert bar_chart({"run": {"train": _result(2, 4)}}, tmp_path / "n.png")["zero_markers"] == 0


def test_sweep_chart_title_and_bands(tmp_path):
    curves = {"run": [(0.0, _result(0, 20)), (1.0, _result(0, 20))]}
    texts = sweep_chart("lighting", curves, tmp_path / "sweep.png")
    assert _is_png(tmp_path / "sweep.png")
    assert "lighting" in texts["title"] and "20 episodes" in texts["title"] and texts["bands"] == 1
    assert texts["legend"] == ["run"] and texts["values"] == ["0.00"]  # the last point's value
    assert texts["xlabel"].startswith("lighting strength") and texts["ylabel"] == "success rate (fraction of episodes)"


def test_learning_curve_png_labels_and_bands_for_a_zero_success_run(tmp_path):
    bench = _script("learning_benchmark")
    rows = [{"env_steps": s, "eval/train/success_rate": 0.0, "eval/heldout/success_rate": 0.0} for s in (1000, 2000)]
    rows.append({"env_steps": 1500, "rollout/success_rate": 0.0})
    cfg = _config(q_filter=False)
    texts = bench.curve_png(rows, tmp_path / "curve.png", cfg, "push-pixels")
    assert _is_png(tmp_path / "curve.png")
    assert texts["title"].startswith("push-pixels: state critic, recurrent actor, demos100 bc8 nofilter, seed 1")
    assert texts["xlabel"] == "env steps (thousands)" and texts["ylabel"] == "success rate (fraction of episodes)"
    assert texts["values"] == ["0.00", "0.00"]  # each evaluated split's last value; none for the rollout average
    assert texts["legend"][:2] == ["train split: in-run evaluation (20 episodes)",
                                   "heldout split: in-run evaluation (20 episodes)"]
    assert texts["bands"] == 2  # one Wilson band per split, none for the training episodes


def _benchmark_json(path: Path, cfg: dict, rates: list[float]) -> Path:
    curve = [{"env_steps": 20000 * (i + 1), "eval/train/success_rate": r} for i, r in enumerate(rates)]
    path.write_text(json.dumps({"benchmark": "learning", "preset": "push-pixels", "config": cfg, "curve": curve,
                                "final_eval": {}, "env_steps": 20000 * len(rates), "updates": 10}))
    return path


def test_compare_runs_labels_from_configs_not_file_names(tmp_path):
    compare = _script("compare_runs")
    a = _benchmark_json(tmp_path / "a.json", _config(), [0.0, 0.5])
    b = _benchmark_json(tmp_path / "b.json", _config(critic="history"), [0.0, 0.0])
    c = _benchmark_json(tmp_path / "c-copy.json", _config(critic="history"), [0.0])
    loaded = [compare.load_run(p) for p in (a, b, c)]
    assert loaded[0][0] == compare.run_summary(a)  # the JSON summary is unchanged
    texts = compare.plot_comparison(loaded, tmp_path / "cmp.png")
    assert _is_png(tmp_path / "cmp.png")
    assert texts["legend"] == ["state critic, demos100 bc8, seed 1, train",
                               "history critic, demos100 bc8, seed 1 [b], train",
                               "history critic, demos100 bc8, seed 1 [c-copy], train"]
    assert texts["title"].startswith("push-pixels, recurrent actor: in-run evaluation success rate")
    assert "20 episodes" in texts["title"] and texts["bands"] == 3
    assert texts["xlabel"] == "env steps (thousands)" and sorted(texts["values"]) == ["0.00", "0.00", "0.50"]


def test_compare_runs_labels_name_the_preset_where_runs_differ_in_it(tmp_path):
    compare = _script("compare_runs")
    a = _benchmark_json(tmp_path / "a.json", _config(), [0.0, 0.5])
    b = _benchmark_json(tmp_path / "b.json", _config(), [0.25])
    report = json.loads(b.read_text())
    b.write_text(json.dumps({**report, "preset": "reach-pixels"}))
    texts = compare.plot_comparison([compare.load_run(p) for p in (a, b)], tmp_path / "cmp.png")
    assert texts["legend"] == ["push-pixels: state critic, demos100 bc8, seed 1, train",
                               "reach-pixels: state critic, demos100 bc8, seed 1, train"]
    assert texts["title"].startswith("push-pixels / reach-pixels, recurrent actor:")


def test_contact_sheet_has_step_and_episode_labels():
    from robo_asym.demo import SHEET_HEADER, SHEET_MARGIN, contact_sheet, episode_label

    frames = [np.full((84, 84, 3), 100, np.uint8)] * 51
    short = [np.full((84, 84, 3), 100, np.uint8)] * 12  # an episode that ended early: 3 columns
    labels = [episode_label(0, {"success": 1.0, "domain": {"texture/table/family": "wood"}}),
              episode_label(1, {"success": 0.0, "domain": {}})]
    assert labels == [["episode 0", "success", "table: wood"], ["episode 1", "failure", "table: ?"]]
    sheet = contact_sheet([frames, short], labels)
    assert sheet.shape == (SHEET_HEADER + 2 * 84, SHEET_MARGIN + 10 * 84, 3) and SHEET_HEADER > 0 and SHEET_MARGIN > 0
    assert (sheet[:SHEET_HEADER, SHEET_MARGIN:SHEET_MARGIN + 84] < 128).any()  # "step 0" above the first column
    for row in range(2):  # each row's label at its left
        assert (sheet[SHEET_HEADER + row * 84:SHEET_HEADER + (row + 1) * 84, :SHEET_MARGIN] < 128).any()
    assert (sheet[SHEET_HEADER + 84:, SHEET_MARGIN + 3 * 84:] == 255).all()  # columns the short episode lacks
    assert (sheet[SHEET_HEADER:SHEET_HEADER + 84, SHEET_MARGIN + 9 * 84:] == 100).all()


def test_t_interval_across_seeds():
    m, lo, hi = t_interval([0.6, 0.8, 1.0])
    assert m == pytest.approx(0.8) and lo == pytest.approx(0.8 - 4.303 * 0.2 / 3 ** 0.5) and hi == 1.0
    assert t_interval([0.5]) == (0.5, 0.5, 0.5)
    # values, not rates: unclipped on request
    m, lo, hi = t_interval([-0.2, 0.0, 0.2], bounds=None)
    assert m == pytest.approx(0.0) and lo == pytest.approx(-4.303 * 0.2 / 3 ** 0.5) and hi == pytest.approx(-lo)
    with pytest.raises(ValueError, match="no values"):
        t_interval([])


def test_mean_band_chart_draws_every_line_its_band_and_the_reference(tmp_path):
    lines = [{"label": "history critic V(h)", "points": [(0, 0.0, -0.1, 0.1), (100, 0.6, 0.5, 0.7)]},
             {"label": "state critic V(s)", "points": [(0, 0.0, -0.2, 0.2), (100, 0.1, -0.1, 0.3)], "style": "--"}]
    texts = mean_band_chart(lines, tmp_path / "c.png", "Heaven-Hell", "training episodes", "V(h0)",
                            reference=(0.6561, "optimum"))
    assert _is_png(tmp_path / "c.png")
    assert texts["legend"] == ["history critic V(h)", "state critic V(s)", "optimum"] and texts["bands"] == 2
    assert (texts["title"], texts["xlabel"], texts["ylabel"]) == ("Heaven-Hell", "training episodes", "V(h0)")


def test_a_peek_sweep_reports_peek_and_decoy_rates_per_critic(tmp_path):
    """The sweep's table from finished runs alone: with peek_push's in-run events, each configuration's row
    has its seeds' mean success, peek rate and decoy rate with their intervals."""
    import json

    from robo_asym.distributed.sweep import SPEC_FILE, SweepSpec, trial_dir, write_report

    spec = SweepSpec(preset="peek-push-percept", seeds=[0, 1], grid={"critic": ["state", "history-state"]})
    (tmp_path / SPEC_FILE).write_text(json.dumps({"preset": spec.preset, "seeds": spec.seeds, "grid": spec.grid}))
    rates = {("state", 0): (0.5, 0.0, 0.5), ("state", 1): (0.4, 0.1, 0.6),
             ("history-state", 0): (0.9, 1.0, 0.0), ("history-state", 1): (0.8, 0.9, 0.1)}
    for t in spec.trials():
        success, peeked, decoy = rates[(t.values["critic"], int(t.values["seed"]))]
        run = trial_dir(tmp_path, t)
        run.mkdir(parents=True)
        row = {"env_steps": 1000, "eval/train/success_rate": success, "eval/train/peeked_rate": peeked,
               "eval/train/decoy_rate": decoy}
        (run / "metrics.jsonl").write_text(json.dumps(row) + "\n")
        (run / "summary.json").write_text(json.dumps({"final": {"stopped_by": "total_steps"}}))
    report = write_report(tmp_path)
    final = report["configs"]["critic=state"]["final"]["train"]
    assert final["n"] == 2 and final["decoy"]["per_seed"] == [0.5, 0.6]
    table = (tmp_path / "sweep.md").read_text()
    assert "| configuration | split | success (95% CI) | peeked rate | decoy rate | seeds |" in table
    row = next(line for line in table.splitlines() if line.startswith("| critic=history-state | train |"))
    assert "0.85 [" in row and "0.95 [" in row and "0.05 [" in row  # success, peeked, decoy means

    # a partial sweep: a configuration with no finished seed keeps its row, and says so
    for seed in (0, 1):
        (trial_dir(tmp_path, next(t for t in spec.trials() if t.values == {"critic": "state", "seed": str(seed)}))
         / "summary.json").write_text(json.dumps({"final": {"stopped_by": "time_limit"}}))
    write_report(tmp_path)
    table = (tmp_path / "sweep.md").read_text()
    assert "| critic=state | - | no final evaluation yet | - | - | 0 | - | 0/2 |" in table
    assert "| critic=history-state | train |" in table


def test_peek_push_results_split_the_episodes_by_whether_the_actor_peeked():
    """by_peek says whether the actor uses the flag: the overall true-pad share mixes peeked and blind
    episodes, so the breakdown must count each group's successes and decoys, and be absent off peek_push."""
    from robo_asym.evaluation.core import events_line, summarise

    def row(success, peeked, decoy):
        return {"success": success, "final_distance": 0.1, "return": -10.0, "peeked": peeked, "decoy": decoy}

    rows = [row(1.0, 1.0, 0.0)] * 3 + [row(0.0, 1.0, 1.0)] + [row(1.0, 0.0, 0.0)] * 2 + [row(0.0, 0.0, 1.0)] * 2 \
        + [row(0.0, 0.0, 0.0)] * 2
    res = summarise(rows, seed=0)
    assert res["by_peek"] == {"peeked": {"episodes": 4, "successes": 3, "decoys": 1},
                              "not_peeked": {"episodes": 6, "successes": 2, "decoys": 2}}
    assert res["peeked_rate"] == pytest.approx(0.4) and res["decoy_rate"] == pytest.approx(0.3)
    line = events_line(res)
    assert "peeked: true pad 3/4, decoy 1/4" in line and "not peeked: true pad 2/6, decoy 2/6" in line
    plain = summarise([{k: v for k, v in r.items() if k not in ("peeked", "decoy")} for r in rows], seed=0)
    assert "by_peek" not in plain and events_line(plain) == ""


def test_seeds_of_one_configuration_are_reported_together_with_a_seed_interval():
    """across_seeds groups runs that differ only in their seed (and in how they were run), labels each
    group by the keys that tell the groups apart, and gives the mean over seeds with a Student-t
    interval besides all episodes pooled; single-seed configurations and the expert's row stay out."""
    from robo_asym.evaluation.core import across_seeds
    from robo_asym.evaluation.report import seeds_table

    def run(critic, seed, k, weights="target", minutes=None, steps=1000):
        cfg = {"seed": seed, "time_limit_minutes": minutes, "agent": {"critic": critic, "gamma": 0.98}}
        return {"config": cfg, "weights": weights, "env_steps": steps,
                "splits": {"train": {**_result(k, 10), "peeked_rate": 0.5, "decoy_rate": 0.1}}}

    # given out of seed order (a shell glob puts s10 before s2), with one seed resumed under a time limit
    runs = {"s2": run("state", 2, 9), "s0": run("state", 0, 5), "s1": run("state", 1, 7, minutes=30),
            "h0": run("history-state", 0, 2), "h1": run("history-state", 1, 4),
            "h0-online": run("history-state", 0, 1, weights="online"), "x0": run("history", 0, 3),
            "expert:push": {"config": {"task": "push"}, "weights": None, "splits": {"train": _result(10, 10)}}}
    groups = across_seeds(runs)
    assert set(groups) == {"critic=state", "critic=history-state"}  # one seed, or the expert: not a group
    state = groups["critic=state"]
    assert state["runs"] == ["s0", "s1", "s2"] and state["seeds"] == [0, 1, 2] and state["duplicates"] == []
    assert state["differs"] == {"agent.critic": "state"} and state["env_steps"] == 1000
    tr = state["splits"]["train"]
    assert tr["per_seed"] == [0.5, 0.7, 0.9]  # in the seeds' order
    m, lo, hi = t_interval([0.5, 0.7, 0.9])
    assert tr["success_rate"] == pytest.approx(m) and tr["ci95"] == pytest.approx([lo, hi]) and tr["n_seeds"] == 3
    assert tr["pooled"] == {"successes": 21, "episodes": 30, "ci95": pytest.approx(list(wilson_interval(21, 30)))}
    assert tr["peeked_rate"] == pytest.approx(0.5) and groups["critic=history-state"]["runs"] == ["h0", "h1"]
    table = seeds_table(groups)
    assert "| critic=state | train | 0.70 [" in table and "| 0.50 / 0.70 / 0.90 | 21/30 [" in table


def test_across_seeds_counts_a_seed_once_and_keeps_runs_of_other_lengths_apart():
    """A copy of a run (or a run and its checkpoint) is one seed, not two: it would narrow the interval
    with the same episodes. A seed stopped early (fewer env steps) is another point, not another seed. A
    key missing in one config and None in another must not give two groups one label (one would be lost)."""
    from robo_asym.evaluation.core import across_seeds

    def run(seed, k, steps=1000, critic="state", **agent):
        return {"config": {"seed": seed, "agent": {"critic": critic, **agent}}, "weights": "target",
                "env_steps": steps, "splits": {"train": _result(k, 10)}}

    groups = across_seeds({"a0": run(0, 5), "a0-copy": run(0, 5), "a1": run(1, 7), "short2": run(2, 1, steps=200)})
    (g,) = groups.values()
    assert g["runs"] == ["a0", "a1"] and g["duplicates"] == ["a0-copy"] and g["splits"]["train"]["n_seeds"] == 2
    mixed = across_seeds({"o0": run(0, 5), "o1": run(1, 5), "n0": run(0, 6, clip=None), "n1": run(1, 6, clip=None),
                          "h0": run(0, 7, critic="history"), "h1": run(1, 7, critic="history")})
    assert sorted(r for g in mixed.values() for r in g["runs"]) == ["h0", "h1", "n0", "n1", "o0", "o1"]
    assert len(mixed) == 3
