"""Model building: MJCF text -> ``mujoco.MjModel`` for a task. No RNG, no rendering."""

from robo_asym.scenes.builder import DISTRACTOR_SLOTS, SCENE_DIR, build_model, fetch_asset_dir, scene_xml

__all__ = ["DISTRACTOR_SLOTS", "SCENE_DIR", "build_model", "fetch_asset_dir", "scene_xml"]
