"""Ship a trained policy: export its actor to ``assets/policies/NAME.pt`` and write its model card.

    .venv/bin/python eval/ship_policy.py runs/bench/pp-broad-state-s1 --name push-pixels \
        [--episodes 100] [--seed 0] [--num-envs 2] [--splits none,train,val,heldout,heldout-photo]

1. ``robo-asym export`` of the run's final checkpoint with the run's own ``eval_weights``;
2. ``robo-asym eval`` of the exported file itself (through ``robo_asym.Policy``, as on the robot) on
   every split, ``--episodes`` each, in the training world the export records;
3. ``NAME.json`` (everything below, machine-readable) and ``NAME.md`` (the model card): recipe,
   preset, revision, seed, env steps, updates, wall time (from the run's benchmark.json when it was
   trained with eval/learning_benchmark.py), machine, and success with a 95% Wilson interval per split.

The policy and card are product assets and belong in git; the run directory does not.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

POLICY_DIR = Path(__file__).resolve().parents[1] / "assets" / "policies"
SPLITS = "none,train,val,heldout,heldout-photo"


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("run", help="run directory (its checkpoints/final.pt is shipped)")
    p.add_argument("--name", required=True, help="file stem under assets/policies/, e.g. push-pixels")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--num-envs", type=int, default=1)
    p.add_argument("--splits", default=SPLITS)
    p.add_argument("--out-dir", default=str(POLICY_DIR), help="where the policy and its card go")
    p.add_argument("--perception", default=None, metavar="ENCODER.pt",
                   help="ship a composed policy: this perception module (eval/perception_probe.py --save-encoder, "
                        "or a composed policy with its card beside it, whose module is reused) feeding RUN, a "
                        "recurrent-percept run (robo-asym export --perception)")
    args = p.parse_args(argv)
    if args.perception and not Path(args.perception).is_file():
        p.error(f"--perception {args.perception}: no such file")
    if args.perception:
        try:
            card = _card_of(args.perception)
        except ValueError as exc:
            p.error(f"--perception: {exc}")
        if card is None:
            p.error(f"--perception {args.perception}: a composed policy, but no model card for it beside it "
                    f"({Path(args.perception).with_suffix('.json')}, naming {Path(args.perception).name}); the "
                    "card says what the module is")
        if Path(args.out_dir, f"{args.name}.pt").resolve() == Path(args.perception).resolve():
            p.error(f"--perception {args.perception} is the file this would write; copy it and its card "
                    "to another folder first, or ship under another --name")
    if not (Path(args.run) / "checkpoints" / "final.pt").is_file():
        p.error(f"{args.run} has no checkpoints/final.pt: ship a finished run (or resume it to its end first)")
    if not args.name.replace("-", "").replace("_", "").isalnum():
        p.error(f"--name must be letters, digits, '-' and '_', got {args.name!r}")
    return args


def _training_facts(run: Path, ckpt: dict[str, Any]) -> dict[str, Any]:
    cfg = ckpt["config"]
    facts: dict[str, Any] = {"env_steps": ckpt["env_steps"], "updates": ckpt["agent"]["num_updates"],
                             "seed": cfg["seed"], "config": cfg}
    config_json = json.loads((run / "config.json").read_text())
    facts.update(revision=config_json.get("revision"), machine=config_json.get("machine"))
    bench = run / "benchmark.json"
    if bench.is_file():
        b = json.loads(bench.read_text())
        facts.update(preset=b.get("preset"), train_wall_s=b.get("train_wall_s"), segments=b.get("segments"))
    distill = ckpt.get("distill")
    if distill is not None:  # a robo-asym distill run: DAgger from a teacher, no critic
        d = distill["config"]
        # its gradient steps are the student's (the agent's own counter is the never-trained critic's)
        facts.update(route="distillation", teacher=distill["teacher"], iterations=distill["iteration"],
                     updates=distill["updates"],
                     beta=f"{d['beta0']:g} x {d['beta_decay']:g}^i", strength_ramp=d.get("strength_ramp", 0),
                     train_wall_s=distill.get("wall_s"),
                     segments=None)
    return facts


def _distilled(facts: dict[str, Any]) -> str:
    """How a robo-asym distill run's actor (or a module student's controller) was trained."""
    ramp = facts.get("strength_ramp") or 0
    ramp = f"; randomisation strength ramped from 0 to full over the first {ramp} iterations" if ramp else ""
    return (f"distilled with DAgger from the {facts['teacher']} teacher ({facts['iterations']} iterations, "
            f"teacher share beta = {facts['beta']}{ramp}; no critic)")


def _start(cfg: dict[str, Any]) -> str:
    if cfg.get("init_encoder"):
        from robo_asym.deploy.policy import is_policy_file  # (a file that is gone reads as an encoder file)

        kind = "a composed policy's module" if is_policy_file(cfg["init_encoder"]) else "a perception probe's"
        return f"encoder from `{cfg['init_encoder']}` ({kind}), the rest seeded"
    if cfg.get("init_actor"):
        warm = cfg.get("critic_warmup_updates")
        return f"actor from `{cfg['init_actor']}`" + (f", its first {warm} updates the critic's alone" if warm else "")
    return "seeded initialisation"


def _wall(wall: float | None, sittings: int) -> str:
    if not wall:
        return "not recorded"
    return f"{wall / 3600:.1f} h" + (f" over {sittings} sitting(s)" if sittings else "")


def _card_of(perception: str | Path) -> dict[str, Any] | None:
    """For a composed policy file: the "perception" facts of the model card beside it that names this file
    (None when that card, its entry or the name is missing). For an encoder file: {} (its facts are in the
    file). Raises ValueError for a policy file that is not a composed one."""
    from robo_asym.deploy.export import MODULAR_ACTOR
    from robo_asym.deploy.policy import Policy, is_policy_file

    if not is_policy_file(perception):
        return {}
    actor = Policy.load(perception).meta.actor
    if actor != MODULAR_ACTOR:
        raise ValueError(f"{perception} is a {actor!r} policy, not a composed one (actor {MODULAR_ACTOR!r}): it "
                         "holds no perception module")
    card = Path(perception).with_suffix(".json")
    try:
        facts = json.loads(card.read_text())
    except (OSError, ValueError):
        return None
    module = facts.get("perception") if isinstance(facts, dict) else None
    return module if isinstance(module, dict) and facts.get("policy") == Path(perception).name else None


def _module_augmentation(module: dict[str, Any]) -> str:
    """How a module's training images were augmented, for its card (empty for files that do not say; the view
    settings only where the file records them)."""
    aug = module.get("augment")
    if not aug:
        return ""
    if aug == "none":
        return ", no augmentation"
    pad = module.get("aug_pad", 4)
    extras = [f"{name} {module[key]:g}{unit}" for key, name, unit in
              (("aug_rotate_deg", "rotation", " deg"), ("aug_zoom", "zoom", ""), ("aug_tilt_deg", "tilt", " deg"),
               ("aug_colour_jitter", "colour jitter", "")) if module.get(key)]
    return (f", {aug} augmentation" + ("" if pad == 4 else f" (pad {pad} px)") +
            (f" with {', '.join(extras)}" if extras else ""))


def module_facts(perception: str | Path) -> dict[str, Any]:
    """What a card records about a perception module: the encoder file's metadata, or, for the module of a
    composed policy, the facts of that policy's own card, with where it was read back from."""
    module = _card_of(perception)
    if module:
        return {**module, "read_back_from": str(perception)}
    from robo_asym.networks.pretrained import read_encoder

    return {"file": str(perception), **read_encoder(perception)["meta"]}


def _module_wall(module: dict[str, Any] | None) -> str:
    if module is None:
        return ""
    if module.get("train_s") is None:
        return " for the controller, plus the perception module's (not recorded in its file)"
    collect = module.get("collect_s") or 0.0
    if collect < 60:  # the probe read its frames from its cache: their rendering is not in this file's clock
        return (f" for the controller, plus {module['train_s'] / 60:.1f} min training the perception module (its "
                "frames came from the probe's cache, so the time that rendered them is not counted)")
    return (f" for the controller, plus {collect / 60:.1f} min collecting and {module['train_s'] / 60:.1f} min "
            "training the perception module")


def card_markdown(name: str, facts: dict[str, Any], results: dict[str, Any], episodes: int, seed: int) -> str:
    cfg, agent = facts["config"], facts["config"]["agent"]
    wall, sittings = facts.get("train_wall_s"), len(facts.get("segments") or [])
    split = cfg["env"]["randomization"]
    split = split["name"] if isinstance(split, dict) else split
    machine = facts.get("machine") or {}
    module = facts.get("perception")
    seen = module if module is not None else cfg["env"]  # a composed policy sees what its module was trained on
    fovy = seen.get("camera_fovy")
    view = f"{seen.get('camera', 'front')} camera" + (f" ({fovy:g} degree field of view)" if fovy else "")
    if seen.get("image_kind", "rgb") == "depth":
        view = f"{view}'s depth map (robo_asym.specs.encode_depth; Policy.act takes float metres)"
    if module is not None:
        err = {k: v for k, v in (module.get("error_cm") or {}).items() if " without " not in k}  # no ablation rows
        reads = ", ".join(f"{k} {v:.1f} cm" for k, v in err.items())
        frames = (f"frames of {module['replay']}'s replay" if module.get("train_on") == "replay" else
                  f"{module['driver']}-driven frames of {module['train_split']}")
        if module.get("mix_policy"):
            frames += f" and {module['mix_frames']:,} frames of episodes driven by {module['mix_policy']}"
        back = module.get("read_back_from")
        back = f", read back from the composed policy {back}" if back else ""
        rel = (" relative to the gripper (whose known position is added back)"
               if module.get("target") == "block-gripper" else "")
        if module.get("readout") == "keypoint":
            cam = module.get("nominal_camera") or {}
            where = (f" (at {', '.join(f'{x:.3f}' for x in cam['position'])} m, {cam['fovy_deg']:g} degree field of "
                     f"view, {cam['size']} px; block resting at z = {module['rest_z']:.3f} m)") if cam else ""
            trained = ("trained by eval/perception_probe.py to find the block and the gripper in the image (their "
                       "true pixels), which it places on the table through the scene's nominal camera"
                       f"{where}, corrected by the gripper's known position,")
            calib = (" That calibration is in the weights: a robot's camera must sit where it says (small offsets "
                     "are what the gripper's correction takes away), with its images framed the same.")
        else:
            trained, calib = f"trained by eval/perception_probe.py to regress the block's position{rel}", ""
        learner = _distilled(facts) if facts.get("route") == "distillation" else \
            f"trained with the asymmetric learner ({agent['critic']} critic, {agent['algo']})"
        how = (f"composed from a perception module and a controller. The module{back} is the actor's CNN "
               f"({module.get('encoder_channels', 32)} channels) with a {module.get('readout', 'linear')} read-out, "
               f"{trained} on {module['frames'] + module.get('extra_frames', 0):,} "
               f"{frames} ({module['updates']:,} updates{_module_augmentation(module)}, seed "
               f"{module['seed']}, revision {module['revision']}; mean error {reads}).{calib} The controller is a "
               f"recurrent-percept actor {learner} ")
        if cfg.get("percept_module"):
            how += ("on this module's own estimates, read off the rendered camera image during training "
                    "(--percept-module), as at run time")
        else:
            how += (f"on the simulator's block position with a per-episode offset of "
                    f"{cfg['env'].get('percept_bias_cm', 0):g} cm and per-step noise of "
                    f"{cfg['env'].get('percept_noise_cm', 0):g} cm; at run time it reads the module's estimate "
                    "instead")
    elif facts.get("route") == "distillation":
        how = _distilled(facts)
    else:
        how = f"trained with the asymmetric learner ({agent['critic']} critic, {agent['algo']})"
    lines = [
        f"# {name}: model card", "",
        f"An exported {'modular' if module is not None else agent['actor']} actor for the {cfg['env']['task']} "
        f"task, {how}, acting from the {view}, "
        "proprioception and the goal. It runs through `robo_asym.Policy` (torch, numpy and OpenCV only).", "",
        "| | |", "|---|---|",
        f"| preset | {facts.get('preset') or 'not recorded (trained without eval/learning_benchmark.py)'} |",
        f"| training split | {split} |",
        f"| weights | {cfg.get('eval_weights', 'online')} |",
        f"| actor's start | {_start(cfg)} |",
        f"| seed | {facts['seed']} |",
        f"| env steps / updates | {facts['env_steps']:,} / {facts['updates']:,} |",
        f"| wall time | {_wall(wall, sittings)}{_module_wall(module)} |",
        f"| revision at start | {facts.get('revision')} |",
        f"| machine | {machine.get('cpu_model', 'unknown')}, {machine.get('cpu_count', '?')} cores |",
        "",
        f"Success of this file, evaluated through `robo_asym.Policy` ({episodes} episodes per split, env seeds "
        f"{seed}..{seed + episodes - 1}; 95% Wilson intervals):", "",
        "| split | success | 95% CI | mean final distance (m) |", "|---|---|---|---|",
    ]
    for split, r in results.items():
        lines.append(f"| {split} | {r['success_rate']:.2f} | [{r['ci95'][0]:.2f}, {r['ci95'][1]:.2f}] | "
                     f"{r['mean_final_distance']:.3f} |")
    also = "" if module is None or cfg.get("percept_module") else \
        " --perception " + ("COMPOSED.pt" if module.get("read_back_from") else "ENCODER.pt")
    lines += ["", "Reproduce: `.venv/bin/python eval/ship_policy.py RUN_DIR --name "
              f"{name} --episodes {episodes} --seed {seed}{also}`."]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> dict[str, Any]:
    from robo_asym.deploy.export import export_policy
    from robo_asym.evaluation.cli import eval_main
    from robo_asym.io import atomic_write_json, atomic_write_text
    from robo_asym.train.checkpoint import load_checkpoint

    args = parse_args(argv)
    run, out_dir = Path(args.run), Path(args.out_dir)
    ckpt = load_checkpoint(run / "checkpoints" / "final.pt")
    facts = _training_facts(run, ckpt)
    trained_on = facts["config"].get("percept_module")
    if trained_on and args.perception:
        raise SystemExit(f"{run} trained on the estimates of {trained_on} (--percept-module) and ships with that "
                         "module; drop --perception")
    if trained_on:  # export_policy composes it with the module it trained on
        if (out_dir / f"{args.name}.pt").resolve() == Path(trained_on).resolve():
            raise SystemExit(f"{run} trained on the module in {trained_on}, the file this would write; ship under "
                             "another --name")
        facts["perception"] = module_facts(trained_on)
    if args.perception:  # read before anything is written: the new card may replace the one it reads
        facts["perception"] = module_facts(args.perception)
    out_dir.mkdir(parents=True, exist_ok=True)
    if args.perception:
        from robo_asym.deploy.export import compose_policy

        policy = compose_policy(args.perception, run / "checkpoints" / "final.pt", out_dir / f"{args.name}.pt")
    else:
        policy = export_policy(run / "checkpoints" / "final.pt", out_dir / f"{args.name}.pt")
    eval_dir = run / f"ship_eval_{args.name}"
    code = eval_main([str(policy), "--splits", args.splits, "--episodes", str(args.episodes), "--seed",
                      str(args.seed), "--num-envs", str(args.num_envs), "--out", str(eval_dir)])
    if code != 0:
        raise SystemExit(f"evaluation of {policy} failed (exit {code})")
    results = json.loads((eval_dir / "eval.json").read_text())["splits"]
    card = {"name": args.name, "policy": policy.name, "episodes": args.episodes, "eval_seed": args.seed,
            "results": results, **{k: v for k, v in facts.items() if k != "config"}, "config": facts["config"]}
    atomic_write_json(out_dir / f"{args.name}.json", card)
    atomic_write_text(out_dir / f"{args.name}.md", card_markdown(args.name, facts, results, args.episodes, args.seed))
    print(f"wrote {policy} ({policy.stat().st_size / 2**20:.1f} MiB), {out_dir / (args.name + '.md')}, "
          f"{out_dir / (args.name + '.json')}")
    return card


if __name__ == "__main__":
    main()
