import os

from robo_asym.rendering import backend


def test_user_choice_is_respected(monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    assert backend.configure_gl() == "osmesa"
    assert os.environ["MUJOCO_GL"] == "osmesa"


def test_setup_error_names_what_was_tried_and_the_fix(monkeypatch):
    monkeypatch.setattr(backend, "_tried", ["egl", "osmesa"])
    monkeypatch.setattr(backend, "_imported_too_late", False)
    msg = str(backend.render_setup_error(RuntimeError("no display")))
    assert "tried: egl, osmesa" in msg and "MUJOCO_GL=egl" in msg and "obs_mode='state'" in msg
