"""Build the MuJoCo model of a Fetch task from the project's scene in ``assets/scenes``.

The robot (``robot.xml``) and its meshes are read from the installed gymnasium-robotics
package, located without importing it (its import prints deprecation notices and pulls in
many environments).

MuJoCo cannot add bodies to a compiled model, so the scene pre-allocates
:data:`DISTRACTOR_SLOTS` distractor slots (``distractor_slot.xml``, one free body each), parked:
hidden, colliding with nothing and gravity-compensated, so the canonical scene looks and moves as
it would without them. The distractors randomisation group turns slots into table clutter.
"""

from __future__ import annotations

import importlib.util
import re
from functools import lru_cache
from pathlib import Path

import mujoco
import numpy as np

SCENE_DIR = Path(__file__).resolve().parents[2] / "assets" / "scenes"
#: Distractor slots in every built scene (the most distractors an episode can show).
DISTRACTOR_SLOTS = 3


@lru_cache(maxsize=1)
def fetch_asset_dir() -> Path:
    """gymnasium-robotics' ``envs/assets/fetch`` folder (robot.xml and, beside it, the meshes)."""
    spec = importlib.util.find_spec("gymnasium_robotics")
    if spec is None or not spec.submodule_search_locations:
        raise RuntimeError(
            "gymnasium-robotics is not installed: robo_asym takes the Fetch robot model from it. "
            "Run `make setup` (or `pip install gymnasium-robotics==1.4.2`)."
        )
    path = Path(list(spec.submodule_search_locations)[0]) / "envs" / "assets" / "fetch"
    if not (path / "robot.xml").is_file():
        raise RuntimeError(f"gymnasium-robotics is installed but {path / 'robot.xml'} is missing")
    return path


def scene_xml(
    *, has_object: bool, gripper_actuated: bool, distractor_slots: int = DISTRACTOR_SLOTS, peek: bool = False
) -> str:
    """The resolved MJCF text of the scene; ``peek`` adds peek_push's marker (``peek_marker.xml``)."""
    if isinstance(distractor_slots, bool) or not isinstance(distractor_slots, int) or distractor_slots < 0:
        raise ValueError(f"distractor_slots must be a whole number >= 0, got {distractor_slots!r}")
    text = (SCENE_DIR / "fetch_scene.xml").read_text()
    obj = (SCENE_DIR / "object_block.xml").read_text() if has_object else ""
    if peek:
        obj += "\n" + (SCENE_DIR / "peek_marker.xml").read_text()
    act = (SCENE_DIR / "gripper_actuators.xml").read_text() if gripper_actuated else ""
    slot = _strip_comment((SCENE_DIR / "distractor_slot.xml").read_text())
    slots = "\n".join(slot.replace("{I}", str(i)) for i in range(distractor_slots))
    return (
        text.replace("{FETCH_DIR}", str(fetch_asset_dir()))
        .replace("{OBJECT}", _strip_comment(obj))
        .replace("{ACTUATORS}", _strip_comment(act))
        .replace("{DISTRACTORS}", slots)
    )


def _strip_comment(fragment: str) -> str:
    """A fragment without its XML comments (they may name placeholders the builder fills in)."""
    return re.sub(r"<!--.*?-->", "", fragment, flags=re.DOTALL).strip()


def build_model(
    *, has_object: bool, gripper_actuated: bool, distractor_slots: int = DISTRACTOR_SLOTS, peek: bool = False
) -> mujoco.MjModel:
    """Compile the scene. The mocap body's helper geoms are made invisible (they would show the
    commanded gripper target as green lines in the actor's image)."""
    model = mujoco.MjModel.from_xml_string(
        scene_xml(has_object=has_object, gripper_actuated=gripper_actuated, distractor_slots=distractor_slots,
                  peek=peek)
    )
    mocap_body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "robot0:mocap")
    model.geom_rgba[np.asarray(model.geom_bodyid) == mocap_body, 3] = 0.0
    return model
