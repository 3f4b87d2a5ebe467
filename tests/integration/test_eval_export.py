"""eval / recordings / export / Policy, on a seconds-long trained run."""

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest

import robo_asym
from robo_asym.cli import main as cli_main
from robo_asym.cli import view_file
from robo_asym.config import load_preset
from robo_asym.deploy import Policy
from robo_asym.deploy.export import export_policy, load_agent
from robo_asym.evaluation import AgentPolicy, evaluate, wilson_interval
from robo_asym.evaluation.cli import eval_main
from robo_asym.evaluation.recording import RolloutRecorder
from robo_asym.train.checkpoint import find_checkpoint
from robo_asym.train.loop import Trainer


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("runs") / "debug"
    Trainer(load_preset("debug"), d, progress=False).run()
    return d


@pytest.fixture(scope="module")
def world_run(tmp_path_factory):
    """A debug run trained in a non-default world: flicker 0.5, strength 0.5, camera strength x2."""
    cfg = load_preset("debug")
    cfg = dataclasses.replace(cfg, env=cfg.env.replace(flicker=0.5, strength=0.5, group_strength={"camera": 2.0}))
    d = tmp_path_factory.mktemp("runs") / "world"
    Trainer(cfg, d, progress=False).run()
    return d


def test_wilson_interval():
    lo, hi = wilson_interval(8, 10)
    assert lo == pytest.approx(0.4902, abs=1e-3) and hi == pytest.approx(0.9433, abs=1e-3)
    assert wilson_interval(0, 20)[0] == 0.0 and wilson_interval(20, 20)[1] == 1.0


@pytest.mark.slow
def test_eval_writes_reports_and_is_deterministic(run_dir, tmp_path):
    args = [str(run_dir), "--expert", "reach", "--splits", "train,heldout", "--episodes", "3", "--seed", "5"]
    assert eval_main(args + ["--out", str(tmp_path / "a")]) == 0
    assert eval_main(args + ["--out", str(tmp_path / "b"), "--num-envs", "2"]) == 0
    a = json.loads((tmp_path / "a" / "eval.json").read_text())
    b = json.loads((tmp_path / "b" / "eval.json").read_text())
    assert a["runs"] == b["runs"]  # same seed, same checkpoint: same numbers, whatever the worker count
    res = a["runs"]["debug"]["splits"]["heldout"]
    assert set(res) >= {"success_rate", "ci95", "episodes", "mean_final_distance", "mean_return"}
    assert res["episodes"] == 3 and a["seed"] == 5 and a["revision"] and a["machine"]["cpu_count"] >= 1
    assert a["runs"]["expert:reach"]["splits"]["train"]["success_rate"] == 1.0
    assert "| expert:reach |" in (tmp_path / "a" / "eval.md").read_text()
    assert (tmp_path / "a" / "eval.png").stat().st_size > 1000


@pytest.mark.slow
def test_sweep_writes_curve(tmp_path):
    assert eval_main(["--expert", "push", "--sweep", "camera", "--levels", "0,2", "--episodes", "2",
                      "--splits", "train", "--out", str(tmp_path)]) == 0
    sweep = json.loads((tmp_path / "sweep_camera.json").read_text())
    assert [p["level"] for p in sweep["runs"]["expert:push"]] == [0.0, 2.0]
    assert (tmp_path / "sweep_camera.png").is_file()


def test_attribution_swaps_one_group_at_a_time(tmp_path):
    assert eval_main(["--expert", "push", "--attribute", "heldout", "--episodes", "1", "--splits", "train",
                      "--out", str(tmp_path)]) == 0
    att = json.loads((tmp_path / "attribute_heldout.json").read_text())["runs"]["expert:push"]
    assert att["base"] == "train" and att["groups"] == ["texture", "lighting", "camera", "dynamics", "distractors"]
    assert list(att["rows"]) == ["train", *(f"{g} from heldout" for g in att["groups"]), "heldout"]
    assert all(r["episodes"] == 1 for r in att["rows"].values())
    assert "| camera from heldout |" in (tmp_path / "attribute_heldout.md").read_text()


def test_eval_bad_input_writes_nothing(run_dir, tmp_path, capsys):
    out = tmp_path / "out"
    assert eval_main([str(run_dir), "--splits", "train,mars", "--out", str(out)]) == 2
    assert "unknown split(s) ['mars']" in capsys.readouterr().err
    assert eval_main([str(tmp_path / "missing"), "--out", str(out)]) == 2
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"garbage")
    assert eval_main([str(bad), "--out", str(out)]) == 2
    assert "corrupt" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        eval_main([str(run_dir), "--sweep", "gravity", "--out", str(out)])
    assert eval_main([str(run_dir), "--expert", "push", "--out", str(out)]) == 2  # different tasks
    assert eval_main([str(run_dir), "--attribute", "mars", "--out", str(out)]) == 2
    assert "unknown --attribute split 'mars'" in capsys.readouterr().err
    assert eval_main([str(run_dir), "--attribute", "train", "--out", str(out)]) == 2  # the run trained on train
    assert "nothing to attribute" in capsys.readouterr().err
    assert not out.exists()


def test_recording_reads_back(run_dir, tmp_path):
    from rerun.chunk import RrdReader

    agent, cfg, _ = load_agent(run_dir)
    taken = []

    class Spy(AgentPolicy):
        def act(self, obs, first):
            a = super().act(obs, first)
            taken.append(a[0].copy())
            return a

    path = tmp_path / "roll.rrd"
    with RolloutRecorder(path) as rec:
        evaluate(Spy(agent), cfg.eval_env("train"), episodes=1, seed=0, recorder=rec, record_episodes=1,
                 q_fn=agent.critic_value)
    rows: dict[str, list] = {}
    for chunk in RrdReader(str(path)).stream().to_chunks():
        rows.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())
    for entity in ("/camera/image", "/world/goal", "/world/geoms/table0", "/critic/q", "/reward", "/success",
                   "/episodes/0/domain", "/world/trajectory/gripper"):
        assert entity in rows, entity
    n_images = sum(b.num_rows for b in rows["/camera/image"])
    assert n_images == 51  # T+1 frames
    import cv2

    blob = np.asarray(rows["/camera/image"][0].column("EncodedImage:blob")[0].values.to_pylist(), dtype=np.uint8)
    img = cv2.imdecode(np.frombuffer(blob.tobytes(), np.uint8), cv2.IMREAD_COLOR)
    assert img.shape == (cfg.env.image_size, cfg.env.image_size, 3)
    logged = {}
    for name in ("dx", "dy", "dz", "gripper"):
        batches = rows[f"/action/{name}"]
        vals = np.concatenate([np.concatenate(b.column("Scalars:scalars").to_pylist()) for b in batches])
        steps = np.concatenate([b.column("step").to_numpy() for b in batches])
        logged[name] = vals[np.argsort(steps)]
    np.testing.assert_allclose(np.stack([logged[n] for n in ("dx", "dy", "dz", "gripper")], 1), np.stack(taken),
                               rtol=0, atol=1e-6)


def test_export_matches_in_process_actor(run_dir, tmp_path):
    path = export_policy(run_dir, tmp_path / "policy.pt")
    policy = Policy.load(path)
    agent, cfg, _ = load_agent(run_dir)
    env = robo_asym.make(cfg.env)
    obs, _ = env.reset(seed=3)
    hidden = agent.initial_hidden(1)
    first = np.ones(1, dtype=bool)
    policy.reset()
    for _ in range(8):
        a_ref, hidden = agent.act({k: v[None] for k, v in obs.items()}, hidden, first, explore=False)
        # the robot loop hands the frame as OpenCV gives it: BGR, any size
        import cv2

        frame = cv2.cvtColor(obs["image"], cv2.COLOR_RGB2BGR)
        a = policy.act(frame, obs["proprio"], obs["desired_goal"], color="bgr")
        np.testing.assert_allclose(a, a_ref[0], rtol=1e-5, atol=1e-6)
        obs, *_ = env.step(a)
        first[:] = False
    env.close()


@pytest.mark.parametrize("core", ["gru", "lstm", "frame-stack"])
def test_an_onnx_export_acts_in_onnx_runtime_as_the_torchscript_policy_does(run_dir, tmp_path, core):
    """`robo-asym export --format onnx`: a valid ONNX graph with named inputs and outputs whose actions, fed its own
    state back, are the TorchScript policy's over an episode's frames (a GRU's one state tensor, an LSTM's two, and
    a frame-stack actor's uint8 frame buffer with its float state)."""
    import onnx
    import onnxruntime

    from robo_asym.deploy.export import onnx_names

    run = run_dir
    if core != "gru":
        cfg = load_preset("debug")
        agent = dataclasses.replace(cfg.agent, **({"core": "lstm"} if core == "lstm" else {"actor": "frame-stack"}))
        run = tmp_path / core
        Trainer(dataclasses.replace(cfg, agent=agent), run, progress=False).run()
    path = export_policy(run, tmp_path / "policy.onnx", fmt="onnx")
    onnx.checker.check_model(onnx.load(str(path)))
    meta = json.loads(path.with_suffix(".onnx.json").read_text())
    n_hidden = len(meta["hidden"])
    assert n_hidden == (1 if core == "gru" else 2)
    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    inputs, outputs = onnx_names(n_hidden)
    assert [i.name for i in session.get_inputs()] == inputs
    assert [o.name for o in session.get_outputs()] == outputs
    policy = Policy.load(export_policy(run, tmp_path / "policy.pt"))
    env = robo_asym.make(load_agent(run)[1].env)
    obs, _ = env.reset(seed=5)
    state = [np.zeros([1, *shape], dtype) for shape, dtype in meta["hidden"]]
    prev = np.zeros((1, meta["action_dim"]), np.float32)
    policy.reset()
    for t in range(8):
        feed = {"image": obs["image"][None], "proprio": obs["proprio"][None].astype(np.float32),
                "desired_goal": obs["desired_goal"][None].astype(np.float32), "prev_action": prev,
                **{f"hidden_{i}": h for i, h in enumerate(state)}, "first": np.array([t == 0])}
        action, *state = session.run(outputs, feed)
        expected = policy.act(obs["image"], obs["proprio"], obs["desired_goal"])
        np.testing.assert_allclose(action[0], expected, rtol=1e-4, atol=1e-5)
        prev = action.astype(np.float32)
        obs, *_ = env.step(expected)
    env.close()


def test_eval_and_export_with_the_target_actor(run_dir, tmp_path, capsys):
    out = tmp_path / "both"
    rrd = tmp_path / "both.rrd"
    assert eval_main([str(run_dir), "--weights", "online,target", "--splits", "train", "--episodes", "2",
                      "--rerun", str(rrd), "--rerun-episodes", "1", "--out", str(out)]) == 0
    runs = json.loads((out / "eval.json").read_text())["runs"]
    from rerun.chunk import RrdReader

    sources = {}  # the recording holds one episode of each row, each labelled with its row
    for chunk in RrdReader(str(rrd)).stream().to_chunks():
        if chunk.entity_path.endswith("/source"):
            batch = chunk.to_record_batch()
            sources[chunk.entity_path] = {c: batch.column(c).to_pylist()[0] for c in batch.schema.names
                                          if c.split(":")[-1] in ("run", "weights", "split")}
    assert sorted(sources) == ["/episodes/0/source", "/episodes/1/source"]
    labels = [{k.split(":")[-1]: (v[0] if isinstance(v, list) else v) for k, v in sources[e].items()}
              for e in sorted(sources)]
    assert labels == [{"run": "debug:online", "weights": "online", "split": "train"},
                      {"run": "debug:target", "weights": "target", "split": "train"}]
    assert [runs[n]["weights"] for n in ("debug:online", "debug:target")] == ["online", "target"]
    assert runs["debug:online"]["splits"] != runs["debug:target"]["splits"]  # two different actors
    agent, cfg, _ = load_agent(run_dir)
    for w in ("online", "target"):  # each row is that actor's own rollout, seed for seed
        ref = evaluate(AgentPolicy(agent, w), cfg.eval_env("train"), episodes=2, seed=0)
        assert runs[f"debug:{w}"]["splits"]["train"] == ref
    # without --weights: the run's own eval_weights (here a copy of the run that names "target")
    from robo_asym.train.checkpoint import load_checkpoint, save_checkpoint

    ck = load_checkpoint(run_dir)
    ck["config"] = {**ck["config"], "eval_weights": "target"}
    payload = {k: v for k, v in ck.items() if k not in ("path", "format")}
    own_ck = save_checkpoint(tmp_path / "own" / "final.pt", payload)
    assert eval_main([str(own_ck), "--splits", "train", "--episodes", "2", "--out", str(tmp_path / "own")]) == 0
    own = json.loads((tmp_path / "own" / "eval.json").read_text())
    assert list(own["runs"]) == ["final.pt"] and own["weights"] == "target"
    assert own["splits"] == runs["debug:target"]["splits"]

    policy = Policy.load(export_policy(own_ck, tmp_path / "target.pt"))  # the run's own weights again
    assert policy.meta.weights == "target"
    assert Policy.load(export_policy(run_dir, tmp_path / "online.pt")).meta.weights == "online"
    env = robo_asym.make(cfg.env)
    obs, _ = env.reset(seed=4)
    hidden, first = agent.initial_hidden(1), np.ones(1, dtype=bool)
    for _ in range(5):
        a_ref, hidden = agent.act({k: v[None] for k, v in obs.items()}, hidden, first, False, weights="target")
        a = policy.act(obs["image"], obs["proprio"], obs["desired_goal"])
        np.testing.assert_allclose(a, a_ref[0], rtol=1e-5, atol=1e-6)
        obs, *_ = env.step(a)
        first[:] = False
    env.close()

    bad = tmp_path / "bad"
    assert eval_main([str(run_dir), "--weights", "ema", "--out", str(bad)]) == 2
    assert "--weights must be distinct names from ['online', 'target'], got 'ema'" in capsys.readouterr().err
    assert eval_main([str(run_dir), "--weights", "target,target", "--out", str(bad)]) == 2
    assert eval_main(["--expert", "reach", "--weights", "target", "--out", str(bad)]) == 2
    assert "--weights applies to trained runs" in capsys.readouterr().err
    assert not bad.exists()
    with pytest.raises(ValueError, match="unknown actor weights 'ema'"):
        export_policy(run_dir, tmp_path / "x.pt", weights="ema")
    assert not (tmp_path / "x.pt").exists()


def test_policy_bad_input_and_resizing(run_dir, tmp_path):
    policy = Policy.load(export_policy(run_dir, tmp_path / "p.pt"))
    with pytest.raises(ValueError, match="3 colour channels"):
        policy.act(np.zeros((48, 64, 4), np.uint8), np.zeros(10), np.zeros(3))
    with pytest.raises(ValueError, match="3 colour channels"):
        policy.act(np.zeros((48, 64), np.uint8), np.zeros(10), np.zeros(3))
    with pytest.raises(ValueError, match="proprio"):
        policy.act(np.zeros((48, 64, 3), np.uint8), np.zeros(7), np.zeros(3))
    assert policy.act(np.zeros((480, 640, 3), np.uint8), np.zeros(10), np.zeros(3)).shape == (4,)
    with pytest.raises(ValueError, match="does not exist"):
        Policy.load(tmp_path / "nope.pt")
    (tmp_path / "junk.pt").write_bytes(b"junk")
    with pytest.raises(ValueError, match="not a loadable"):
        Policy.load(tmp_path / "junk.pt")


def test_state_actor_is_not_exportable(tmp_path):
    import dataclasses

    cfg = load_preset("debug")
    cfg = dataclasses.replace(cfg, total_steps=100, agent=dataclasses.replace(cfg.agent, actor="state"))
    Trainer(cfg, tmp_path / "run", progress=False).run()
    with pytest.raises(ValueError, match="privileged"):
        export_policy(tmp_path / "run", tmp_path / "p.pt")
    assert not (tmp_path / "p.pt").exists()


def test_deploy_layer_does_not_import_mujoco():
    # gymnasium (pure Python) is imported to register the env ids; MuJoCo and the simulator are not.
    code = "import sys, robo_asym.deploy; print('mujoco' in sys.modules, 'robo_asym.envs' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["False", "False"]


def test_layers_import_downward_only():
    code = (
        "import sys, robo_asym.envs, robo_asym.replay;"
        "print('torch' in sys.modules);"
        "import robo_asym.algorithms.td3; print('rerun' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["False", "False"]  # the env never imports torch; the algorithm never imports rerun


def test_view_without_display_explains(tmp_path):
    f = tmp_path / "x.rrd"
    f.write_bytes(b"")
    code, msg = view_file(str(f), environ={})
    assert code == 0 and "no display" in msg and "rerun" in msg
    code, msg = view_file(str(tmp_path / "missing.rrd"), environ={})
    assert code == 2 and "does not exist" in msg


def test_cli_help_for_each_subcommand(capsys):
    for sub in (["bench", "--help"], ["demo", "--help"], ["export", "--help"], ["view", "--help"], ["eval", "--help"]):
        with pytest.raises(SystemExit) as e:
            cli_main(sub)
        assert e.value.code == 0
    with pytest.raises(SystemExit):
        cli_main(["train", "--help"])
    assert "--critic" in capsys.readouterr().out


def test_a_bfloat16_run_is_evaluated_in_float32_where_bfloat16_is_emulated(run_dir, tmp_path, monkeypatch, capsys):
    import robo_asym.networks as networks
    from robo_asym.networks import ConvEncoder
    from robo_asym.train.checkpoint import load_checkpoint, save_checkpoint

    ck = load_checkpoint(run_dir)
    ck["config"] = {**ck["config"], "agent": {**ck["config"]["agent"], "encoder_precision": "bfloat16"}}
    ck["agent"] = {**ck["agent"], "config": {**ck["agent"]["config"], "encoder_precision": "bfloat16"}}
    path = save_checkpoint(tmp_path / "bf16" / "final.pt", {k: v for k, v in ck.items() if k not in ("path", "format")})

    def precisions(agent):
        return {m.precision for net in (agent.actor, agent.critic, agent.actor_target, agent.critic_target)
                for m in net.modules() if isinstance(m, ConvEncoder)}

    monkeypatch.setattr(networks, "native_bfloat16", lambda device: True)
    agent, _, _ = load_agent(path)
    assert precisions(agent) == {"bfloat16"} and "note:" not in capsys.readouterr().err
    monkeypatch.setattr(networks, "native_bfloat16", lambda device: False)  # an AVX2-only CPU
    agent, cfg, _ = load_agent(path)
    assert precisions(agent) == {"float32"} and agent.cfg.encoder_precision == "float32"
    assert "trained its conv stacks in bfloat16" in capsys.readouterr().err
    assert cfg.agent.encoder_precision == "bfloat16"  # the run's own config still says how it trained
    ref, _, _ = load_agent(run_dir)  # same weights, float32 from the start: the same actions
    obs = {k: v[None] for k, v in robo_asym.make(cfg.env).reset(seed=1)[0].items()}
    first = np.ones(1, dtype=bool)
    a, _ = agent.act(obs, agent.initial_hidden(1), first, explore=False)
    b, _ = ref.act(obs, ref.initial_hidden(1), first, explore=False)
    np.testing.assert_array_equal(a, b)


def test_eval_defaults_to_the_run_s_own_world_and_overrides_apply_to_every_row(world_run, tmp_path):
    agent, cfg, _ = load_agent(world_run)
    assert (cfg.env.flicker, cfg.env.strength, cfg.env.group_strength) == (0.5, 0.5, {"camera": 2.0})
    args = [str(world_run), "--splits", "train,heldout", "--episodes", "2"]
    assert eval_main(args + ["--out", str(tmp_path / "own")]) == 0
    own = json.loads((tmp_path / "own" / "eval.json").read_text())
    assert own["overrides"] == {} and own["env"] == own["runs"]["world"]["env"]
    for split in ("train", "heldout"):
        env = cfg.eval_env(split)  # the training world, only the split replaced
        assert own["runs"]["world"]["env"][split] == env.to_dict()
        ref = evaluate(AgentPolicy(agent), env, episodes=2, seed=0)
        assert own["runs"]["world"]["splits"][split] == ref
        assert ref != evaluate(AgentPolicy(agent), env.replace(flicker=0.0), episodes=2, seed=0)  # flicker matters

    # --flicker / --strength override the run's values, for the expert row as well, and say so
    assert eval_main(args + ["--flicker", "0", "--strength", "1", "--expert", "reach",
                             "--out", str(tmp_path / "over")]) == 0
    over = json.loads((tmp_path / "over" / "eval.json").read_text())
    assert over["overrides"] == {"flicker": 0.0, "strength": 1.0}
    for split in ("train", "heldout"):
        env = cfg.eval_env(split).replace(flicker=0.0, strength=1.0)
        assert over["runs"]["world"]["env"][split] == env.to_dict()
        assert env.group_strength == {"camera": 2.0}  # what is not overridden stays the run's own
        assert over["runs"]["world"]["splits"][split] == evaluate(AgentPolicy(agent), env, episodes=2, seed=0)
        assert over["runs"]["world"]["splits"][split] != own["runs"]["world"]["splits"][split]
        expert_env = over["runs"]["expert:reach"]["env"][split]
        assert (expert_env["image_size"], expert_env["camera"], expert_env["flicker"], expert_env["strength"],
                expert_env["group_strength"]) == (84, "front", 0.0, 1.0, {})
    bad = tmp_path / "bad"
    assert eval_main(args + ["--flicker", "1.5", "--out", str(bad)]) == 2
    assert eval_main(args + ["--strength", "-1", "--out", str(bad)]) == 2
    assert eval_main(args + ["--strength", "nan", "--out", str(bad)]) == 2
    assert not bad.exists()


def test_each_checkpoint_is_loaded_once_and_sweeps_and_attribution_use_the_run_s_world(world_run, tmp_path,
                                                                                         monkeypatch):
    import robo_asym.deploy.export as export

    loads = []

    def counting_load_agent(path, *a, **kw):
        loads.append(str(path))
        return load_agent(path, *a, **kw)

    monkeypatch.setattr(export, "load_agent", counting_load_agent)
    out = tmp_path / "all"
    assert eval_main([str(world_run), "--weights", "online,target", "--splits", "none,train,heldout",
                      "--episodes", "1", "--sweep", "camera", "--levels", "0,1", "--attribute", "heldout",
                      "--rerun", str(tmp_path / "all.rrd"), "--rerun-episodes", "1", "--out", str(out)]) == 0
    assert loads == [str(world_run)]  # one load for 2 weight rows x 3 splits, 2 sweep levels, 6 attribution rows
    _, cfg, _ = load_agent(world_run)
    sweep = json.loads((out / "sweep_camera.json").read_text())["runs"]["world:online"]
    assert [p["env"] for p in sweep] == [cfg.eval_env("train").replace(group_strength={"camera": lv}).to_dict()
                                         for lv in (0.0, 1.0)]
    att = json.loads((out / "attribute_heldout.json").read_text())["runs"]["world:target"]
    assert att["base"] == "train" and att["env"] == cfg.env.to_dict()


def test_workers_evaluate_a_split_registered_only_in_this_process(world_run, tmp_path, request):
    from robo_asym.randomisation import get_split, register_split, splits

    spec = get_split("train").to_dict()
    spec["groups"]["camera"]["fovy_deg"] = [4.0, 8.0]
    spec["groups"].pop("noise")
    register_split("mine", spec)
    request.addfinalizer(lambda: splits._REGISTRY.pop("mine", None))
    args = [str(world_run), "--splits", "mine,train", "--episodes", "3", "--seed", "2"]
    assert eval_main(args + ["--out", str(tmp_path / "one")]) == 0
    assert eval_main(args + ["--out", str(tmp_path / "two"), "--num-envs", "2"]) == 0
    one = json.loads((tmp_path / "one" / "eval.json").read_text())["runs"]
    two = json.loads((tmp_path / "two" / "eval.json").read_text())["runs"]
    assert one == two
    assert one["world"]["splits"]["mine"] != one["world"]["splits"]["train"]


@pytest.mark.slow
def test_eval_of_an_exported_policy_equals_eval_of_its_run(world_run, tmp_path):
    """`robo-asym eval policy.pt` runs what a robot would run (robo_asym.Policy), in the world the
    run was trained in (the export records it): the same episodes as evaluating the run itself."""
    policy_file = export_policy(world_run, tmp_path / "policy.pt")
    common = ["--splits", "train,heldout", "--episodes", "3", "--seed", "2"]
    assert eval_main([str(world_run), *common, "--out", str(tmp_path / "run")]) == 0
    assert eval_main([str(policy_file), *common, "--out", str(tmp_path / "exported")]) == 0
    run = json.loads((tmp_path / "run" / "eval.json").read_text())
    exported = json.loads((tmp_path / "exported" / "eval.json").read_text())
    assert exported["runs"]["policy.pt"]["env"] == run["runs"]["world"]["env"]  # flicker 0.5, strength 0.5 ...
    for split in ("train", "heldout"):
        a, b = run["runs"]["world"]["splits"][split], exported["runs"]["policy.pt"]["splits"][split]
        assert a["successes"] == b["successes"]
        assert a["mean_final_distance"] == pytest.approx(b["mean_final_distance"], abs=1e-5)
    assert eval_main([str(policy_file), "--weights", "online", "--episodes", "1",
                      "--out", str(tmp_path / "x")]) == 2  # an export's weights are fixed


def test_policy_load_names_a_training_checkpoint(run_dir):
    with pytest.raises(ValueError, match=r"is a training checkpoint, not an exported policy; make one with "
                                         r"`robo-asym export RUN_DIR --out policy.pt`"):
        Policy.load(run_dir / "checkpoints" / "final.pt")


def test_policy_refuses_non_finite_and_malformed_inputs_naming_them(run_dir, tmp_path):
    policy = Policy.load(export_policy(run_dir, tmp_path / "p.pt"))
    frame, proprio, goal = np.zeros((48, 48, 3), np.uint8), np.zeros(10), np.zeros(3)
    cases = [
        (dict(proprio=np.r_[np.zeros(9), np.nan]), "proprio contains NaN or inf at index [9]: refusing to act on it"),
        (dict(proprio=np.r_[np.inf, np.zeros(9)]), "proprio contains NaN or inf at index [0]"),
        (dict(desired_goal=[0.0, np.nan, 0.0]), "desired_goal contains NaN or inf at index [1]"),
        (dict(desired_goal=np.zeros(4)), "desired_goal must have 3 values, got shape (4,)"),
        (dict(proprio=np.array(["a"] * 10)), "proprio must be numbers, got dtype <U1"),
        (dict(image=np.zeros((48, 48, 3), np.float32)), "image must be uint8, got float32"),
    ]
    for change, message in cases:
        args = {"image": frame, "proprio": proprio, "desired_goal": goal, **change}
        with pytest.raises(ValueError) as err:
            policy.act(**args)
        assert message in str(err.value)
    # a non-finite action is never returned: here the network's own output is made NaN
    bad = Policy.load(tmp_path / "p.pt")
    real = bad.module
    bad.module = lambda *a: (real(*a)[0] * float("nan"), real(*a)[1])
    with pytest.raises(RuntimeError, match="non-finite action"):
        bad.act(frame, proprio, goal)


def test_policy_centre_crop_is_exact_and_the_crop_box_is_configurable(run_dir, tmp_path):
    """A 640x480 frame whose centre square is the training image (upscaled x15) acts exactly as the
    training image: the frame is cropped to the training aspect, not squashed."""
    import cv2

    policy = Policy.load(export_policy(run_dir, tmp_path / "p.pt"))
    s = policy.meta.image_size  # 32 in the debug preset: 480 = 15 x 32
    rng = np.random.default_rng(0)
    train_image = rng.integers(0, 255, (s, s, 3), dtype=np.uint8)
    frame = rng.integers(0, 255, (480, 640, 3), dtype=np.uint8)
    frame[:, 80:560] = cv2.resize(train_image, (480, 480), interpolation=cv2.INTER_NEAREST)
    proprio, goal = rng.normal(size=10), rng.normal(size=3)
    policy.reset()
    ref = policy.act(train_image, proprio, goal)
    policy.reset()
    np.testing.assert_array_equal(policy.act(frame, proprio, goal), ref)
    squashed = cv2.resize(frame, (s, s), interpolation=cv2.INTER_AREA)
    policy.reset()
    assert not np.array_equal(policy.act(squashed, proprio, goal), ref)  # what the old squash gave
    # a calibrated crop box, given at export (recorded in the metadata) or at load
    shifted = np.zeros((480, 640, 3), np.uint8)
    shifted[0:480, 0:480] = frame[:, 80:560]
    boxed = Policy.load(export_policy(run_dir, tmp_path / "c.pt", crop=(0, 0, 480, 480)))
    assert boxed.meta.crop == [0, 0, 480, 480]
    np.testing.assert_array_equal(boxed.act(shifted, proprio, goal), ref)
    with pytest.raises(ValueError, match="does not fit a 320x240 frame"):
        boxed.act(np.zeros((240, 320, 3), np.uint8), proprio, goal)
    with pytest.raises(ValueError, match="square width == height"):
        Policy.load(tmp_path / "p.pt", crop=(0, 0, 640, 480))


@pytest.mark.slow
def test_ship_policy_exports_evaluates_and_writes_the_model_card(run_dir, tmp_path):
    """eval/ship_policy.py: the shipped file is the export, its card's numbers are that file's own eval."""
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location("ship_policy", Path(__file__).parents[2] / "eval" / "ship_policy.py")
    ship = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ship)
    card = ship.main([str(run_dir), "--name", "debug-smoke", "--episodes", "2", "--splits", "train,heldout",
                      "--out-dir", str(tmp_path)])
    policy = Policy.load(tmp_path / "debug-smoke.pt")
    assert policy.meta.weights == card["config"]["eval_weights"] and (tmp_path / "debug-smoke.pt").stat().st_size < 5e6
    saved = json.loads((tmp_path / "debug-smoke.json").read_text())
    assert set(saved["results"]) == {"train", "heldout"} and saved["env_steps"] == card["env_steps"] > 0
    agent, cfg, _ = load_agent(run_dir)
    ref = evaluate(AgentPolicy(agent, cfg.eval_weights), cfg.eval_env("heldout"), episodes=2, seed=0)
    assert saved["results"]["heldout"]["successes"] == ref["successes"]
    text = (tmp_path / "debug-smoke.md").read_text()
    assert "| heldout |" in text and "| seed | 0 |" in text and "95% Wilson" in text
    with pytest.raises(SystemExit):
        ship.main([str(tmp_path / "missing"), "--name", "x", "--out-dir", str(tmp_path)])


def test_demo_evaluates_every_shipped_policy(run_dir, tmp_path):
    from robo_asym.demo import evaluate_shipped_policies

    assert evaluate_shipped_policies(tmp_path / "none", policy_dir=tmp_path / "empty") == []
    (tmp_path / "policies").mkdir()
    export_policy(run_dir, tmp_path / "policies" / "mine.pt")
    [where] = evaluate_shipped_policies(tmp_path / "shipped", policy_dir=tmp_path / "policies", episodes=1)
    report = json.loads((where / "eval.json").read_text())
    assert set(report["splits"]) == {"train", "heldout", "heldout-photo"}
    assert (where / "rollouts.rrd").stat().st_size > 0


def test_eval_reports_peek_push_episodes_by_whether_they_peeked(tmp_path):
    """What a user reads to tell a flag-using actor from a blind one: eval.json's by_peek and eval.md's
    task events (the scripted expert always peeks and always ends on the true pad)."""
    assert eval_main(["--expert", "peek_push", "--splits", "train", "--episodes", "2", "--seed", "3",
                      "--out", str(tmp_path)]) == 0
    res = json.loads((tmp_path / "eval.json").read_text())["runs"]["expert:peek_push"]["splits"]["train"]
    assert res["by_peek"] == {"peeked": {"episodes": 2, "successes": 2, "decoys": 0},
                              "not_peeked": {"episodes": 0, "successes": 0, "decoys": 0}}
    md = (tmp_path / "eval.md").read_text()
    assert "## Task events" in md and "expert:peek_push, train: peeked 1.00; decoy 0.00; peeked: true pad 2/2" in md


def test_eval_reports_seeds_of_one_configuration_together(run_dir, tmp_path):
    """Two runs that differ only in their training seed get the across-seeds section: eval.json's
    across_seeds, eval.md's table and eval_seeds.png (a second seed made by relabelling the checkpoint)."""
    import shutil

    import torch

    other = tmp_path / "debug-seed1"
    shutil.copytree(run_dir, other)
    ckpt_path = find_checkpoint(other)
    ckpt = torch.load(ckpt_path, map_location="cpu", weights_only=False)
    seed = int(ckpt["config"]["seed"])
    ckpt["config"]["seed"] = seed + 1
    torch.save(ckpt, ckpt_path)
    assert eval_main([str(run_dir), str(other), "--splits", "train", "--episodes", "2", "--seed", "1",
                      "--out", str(tmp_path / "out")]) == 0
    report = json.loads((tmp_path / "out" / "eval.json").read_text())
    (label, group), = report["across_seeds"].items()
    assert label == "debug and its other seeds" and group["runs"] == ["debug", "debug-seed1"]
    assert group["seeds"] == [seed, seed + 1] and group["splits"]["train"]["n_seeds"] == 2
    assert group["splits"]["train"]["pooled"]["episodes"] == 4
    assert f"| {label} | train |" in (tmp_path / "out" / "eval.md").read_text()
    assert (tmp_path / "out" / "eval_seeds.png").stat().st_size > 1000
