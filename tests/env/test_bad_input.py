"""Bad options raise a ValueError naming the valid choices, before any MuJoCo work."""

import pytest

import robo_asym
import robo_asym.scenes.builder as builder


@pytest.fixture(autouse=True)
def no_model_building(monkeypatch):
    def boom(**_):
        raise AssertionError("MuJoCo work started before the options were validated")

    monkeypatch.setattr(builder, "build_model", boom)


@pytest.mark.parametrize(
    "kwargs, fragment",
    [
        ({"task": "stack"}, "valid: ['peek_push', 'pick_and_place', 'push', 'reach']"),
        ({"randomization": "winter"}, "valid: ["),
        ({"camera": "top"}, "valid: ['front', 'side', 'wrist']"),
        ({"groups": ["textures"]},
         "valid: ['texture', 'colour', 'lighting', 'camera', 'dynamics', 'noise', 'distractors']"),
        ({"group_strength": {"light": 1.0}}, "valid:"),
        ({"strength": -0.5}, "strength must be a finite number >= 0"),
        ({"strength": float("nan")}, "strength must be"),
        ({"image_size": 8}, "16..1024"),
        ({"image_size": 2048}, "16..1024"),
        ({"image_size": 84.0}, "16..1024"),
        ({"camera_fovy": 5}, "camera_fovy must be None (the scene's field of view) or degrees in [10, 120]"),
        ({"camera_fovy": "wide"}, "camera_fovy must be"),
        ({"flicker": 1.5}, "[0, 1]"),
        ({"flicker": -0.1}, "[0, 1]"),
        ({"obs_mode": "rgb"}, "valid: ['pixels', 'state', 'percept']"),
        ({"task": "reach", "obs_mode": "percept"}, "obs_mode='percept' needs a task with an object"),
        ({"bogus_option": 1}, "unknown option"),
    ],
)
def test_bad_option(kwargs, fragment):
    kwargs = dict(kwargs)
    task = kwargs.pop("task", "push")
    with pytest.raises(ValueError) as err:
        robo_asym.make(task, **kwargs)
    assert fragment in str(err.value)


def test_bad_split_definition():
    from robo_asym.randomisation import register_split

    with pytest.raises(ValueError, match="unknown group 'sound'"):
        register_split("x", {"groups": {"sound": {}}})
    with pytest.raises(ValueError, match="unknown texture family"):
        register_split(
            "y",
            {"groups": {"texture": {"slots": ["table"], "families": ["plaid"], "hues": [[0, 1]],
                                    "saturation": [0, 1], "value": [0, 1]}}},
        )
    with pytest.raises(ValueError, match="lo <= hi"):
        camera = {"position": [0.2, 0.1], "rotation_deg": [0, 1], "fovy_deg": [0, 1]}
        register_split("z", {"groups": {"camera": camera}})
