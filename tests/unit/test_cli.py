"""The command line's messages: one line per usage error, help that says which defaults it shows and lists
the valid splits, eval's defaults, no RST markup, and which help paths stay free of torch. Nothing trains."""

import os
import subprocess
import sys

import pytest

from robo_asym.cli import build_parser, plain_help
from robo_asym.distill.cli import distill_main
from robo_asym.evaluation.cli import build_parser as eval_parser
from robo_asym.randomisation import available_splits
from robo_asym.train.cli import train_main

SPLITS = ", ".join(available_splits())
CHOICES = "{" + ",".join(available_splits()) + "}"


def _one_line(err: str, prog: str) -> str:
    """The single error line of ``err``, checking that nothing else was printed (no tyro box, no second line)."""
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert "╭" not in err and "invalid arguments" not in err and err.count("error:") == 1, err
    assert lines[0].startswith(f"{prog}: error: ") and lines[0].endswith(f" (see {prog} --help)"), err
    return lines[0]


@pytest.mark.parametrize("args, message", [
    (["--critic", "oracle"],
     "robo-asym train: error: invalid value 'oracle' for --critic; valid: state, history-state, history "
     "(see robo-asym train --help)"),
    (["--randomization", "nope"],
     f"robo-asym train: error: invalid value 'nope' for --randomization; valid: {SPLITS} (see robo-asym train --help)"),
    (["--eval-splits", "train", "mars"],
     f"robo-asym train: error: invalid value 'mars' for --eval-splits; valid: {SPLITS} (see robo-asym train --help)"),
    (["--total-steps", "0"],
     "robo-asym train: error: --total-steps must be a whole number >= 1, got 0 (see robo-asym train --help)"),
    (["--total-steps", "abc"],
     "robo-asym train: error: invalid value for --total-steps (INT): invalid literal for int() with base 10: 'abc' "
     "(see robo-asym train --help)"),
    (["--total-steps"], "robo-asym train: error: --total-steps needs a value (see robo-asym train --help)"),
    (["--critic-warmup-updates", "100"],
     "robo-asym train: error: critic_warmup_updates=100 keeps the actor at the weights it starts from, and this "
     "run's actor starts random; give init_actor (a run to fine-tune), or set it to 0 (see robo-asym train --help)"),
    (["--critic-warmup-updates", "-5"],
     "robo-asym train: error: --critic-warmup-updates must be a whole number >= 0, got -5 "
     "(see robo-asym train --help)"),
])
def test_train_usage_errors_are_one_line(tmp_path, capsys, args, message):
    assert train_main(["--preset", "debug", *args, "--out", str(tmp_path / "run")]) == 2
    out = capsys.readouterr()
    assert _one_line(out.err, "robo-asym train") == message and out.out == ""
    assert not (tmp_path / "run").exists()


def test_a_misspelt_flag_is_named_with_its_nearest_flags(tmp_path, capsys):
    assert train_main(["--preset", "debug", "--critc", "state", "--out", str(tmp_path / "run")]) == 2
    line = _one_line(capsys.readouterr().err, "robo-asym train")
    assert line.startswith("robo-asym train: error: unrecognized arguments: --critc state; did you mean --critic")
    assert train_main(["--preset", "debug", "--bogus", "3", "--out", str(tmp_path / "run")]) == 2
    assert _one_line(capsys.readouterr().err, "robo-asym train") == (
        "robo-asym train: error: unrecognized arguments: --bogus 3 (see robo-asym train --help)")


def test_resume_usage_errors_are_one_line(tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    assert train_main(["--resume", str(run), "--total-steps", "abc"]) == 2
    assert capsys.readouterr().err == "robo-asym train: error: argument --total-steps: invalid int value: 'abc'\n"
    assert train_main(["--resume", str(run), "--critic", "history"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "usage:" not in err and "only --total-steps, --time-limit-minutes" in err


def test_distill_usage_errors_are_one_line(tmp_path, capsys):
    assert distill_main(["--teacher", "expert", "--out", str(tmp_path / "d"), "--randomization", "bad"]) == 2
    assert _one_line(capsys.readouterr().err, "robo-asym distill") == (
        f"robo-asym distill: error: invalid value 'bad' for --randomization; valid: {SPLITS} "
        "(see robo-asym distill --help)")
    assert not (tmp_path / "d").exists()


def _help(capsys, monkeypatch, main, args) -> str:
    monkeypatch.setenv("COLUMNS", "100")
    with pytest.raises(SystemExit) as exit_:
        main(args)
    assert exit_.value.code in (0, None)
    return capsys.readouterr().out


def _flat(text: str) -> str:
    """tyro's boxed help with its frame and line wraps removed: where a long help text wraps depends on
    the widest flag, which any new field may change."""
    return " ".join(text.replace("\u2502", " ").split())


def test_train_help_says_which_defaults_it_shows_and_lists_the_splits(capsys, monkeypatch):
    text = _help(capsys, monkeypatch, train_main, ["--help"])
    assert "- defaults shown: no --preset given, so the built-in defaults (task push, 100000" in text
    assert "robo-asym train --preset NAME --help shows that preset's defaults" in text
    assert f"--randomization {CHOICES}" in text and "--eval-splits [" + CHOICES in text
    assert "(default: 100000)" in _flat(text)
    text = _help(capsys, monkeypatch, train_main, ["--preset", "debug", "--help"])
    assert "- defaults shown: preset 'debug' (train/debug.json)" in text and "(default: 300)" in _flat(text)
    assert "(default: 100000)" not in _flat(text)


def test_distill_help_says_which_defaults_it_shows(capsys, monkeypatch):
    text = _help(capsys, monkeypatch, distill_main, ["--help"])
    assert "- defaults shown: no --preset given" in text and "robo-asym distill --preset NAME --help" in text
    assert f"--randomization {CHOICES}" in text


def test_eval_help_shows_defaults_and_help_has_no_rst_markup():
    text = " ".join(eval_parser().format_help().split())
    for default in ("(default: 50)", "(default: 0)", "(default: none,train,heldout)", "(default: 2)",
                    "(default: 0,0.5,1,1.5,2)", "(default: 1)"):
        assert default in text, default
    assert f"of: {SPLITS}" in text
    for help_text in (eval_parser().format_help(), build_parser().format_help()):
        assert "``" not in help_text and ":class:" not in help_text
    assert build_parser().format_help().count("robo-asym: command-line entry point") == 1
    assert plain_help("``a`` :class:`~x.y.Z` :mod:`p.q`") == "a Z p.q"


_MODULES_AFTER_HELP = """
import contextlib, io, sys
from robo_asym.cli import main
with contextlib.redirect_stdout(io.StringIO()):
    try:
        main(sys.argv[1:])
    except SystemExit as exc:
        assert exc.code in (0, None), exc.code
print(" ".join(m for m in ("torch", "matplotlib") if m in sys.modules))
"""


def _heavy_modules_after_help(*args: str) -> set[str]:
    r = subprocess.run([sys.executable, "-c", _MODULES_AFTER_HELP, *args], capture_output=True, text=True,
                       env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}, timeout=300)
    assert r.returncode == 0, r.stderr
    return set(r.stdout.split())


@pytest.mark.parametrize("args", [["--help"], ["eval", "--help"], ["export", "--help"], ["view", "--help"]])
def test_help_does_not_import_torch(args):
    assert _heavy_modules_after_help(*args) == set()


@pytest.mark.parametrize("command", ["train", "distill"])
def test_train_and_distill_help_do_not_import_torch(command):
    assert _heavy_modules_after_help(command, "--help") == set()
