"""Run an exported actor in a real robot loop.

    policy = robo_asym.Policy.load("policy.pt")
    policy.reset()                      # at every episode start
    action = policy.act(frame, proprio, goal, color="bgr")   # frame straight from OpenCV

``frame`` may have any size: it is resized to the training resolution with OpenCV (INTER_AREA)
and converted to RGB as in training. ``proprio`` follows robo_asym.specs.PROPRIO_LAYOUT
(gripper position, gripper velocity * dt, finger positions, finger velocities * dt), the goal is
the 3-D target. Depends on torch, numpy and OpenCV only.
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch

METADATA_FILE = "robo_asym.json"
FORMAT = "robo_asym.policy/1"


@dataclass(frozen=True)
class PolicyMetadata:
    """What the exported file says about its inputs."""

    format: str
    task: str
    actor: str
    image_size: int
    proprio_dim: int
    goal_dim: int
    action_dim: int
    hidden: list  # [[shape without batch, dtype], ...]
    version: str
    source_checkpoint: str
    color_order: str = "rgb"
    resize_interpolation: str = "area"
    weights: str = "online"  # which actor weights were exported: online or target (Polyak average)
    env: dict | None = None  # the training world (EnvConfig dict, split spec included); None before 0.1.0's env config

    def to_json(self) -> str:
        return json.dumps(self.__dict__)


def _archive_names(path: Path) -> list[str]:
    try:
        with zipfile.ZipFile(path) as z:
            return z.namelist()
    except (zipfile.BadZipFile, OSError):
        return []


def is_policy_file(path: str | Path) -> bool:
    """Whether ``path`` is a policy written by ``robo-asym export`` (TorchScript with robo_asym metadata)."""
    return any(n.endswith(f"extra/{METADATA_FILE}") for n in _archive_names(Path(path)))


def _is_training_checkpoint(path: Path) -> bool:
    names = _archive_names(path)
    return any(n.endswith("/data.pkl") for n in names) and not any(n.endswith("/constants.pkl") for n in names)


class Policy:
    """A loaded actor with its recurrent (or frame-stack) memory. Not thread-safe; batch size 1."""

    def __init__(self, module: torch.jit.ScriptModule, meta: PolicyMetadata) -> None:
        self.module = module
        self.meta = meta
        self._hidden: tuple[torch.Tensor, ...] = ()
        self._prev = torch.zeros(1, meta.action_dim)
        self._first = True
        self.reset()

    @classmethod
    def load(cls, path: str | Path) -> Policy:
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"policy file {path} does not exist")
        if _is_training_checkpoint(path):
            raise ValueError(f"{path} is a training checkpoint, not an exported policy; make one with "
                             f"`robo-asym export RUN_DIR --out policy.pt`")
        extra = {METADATA_FILE: ""}
        try:
            module = torch.jit.load(str(path), map_location="cpu", _extra_files=extra)
        except Exception as exc:  # noqa: BLE001
            raise ValueError(f"{path} is not a loadable TorchScript policy: {exc}") from exc
        if not extra[METADATA_FILE]:
            raise ValueError(f"{path} has no {METADATA_FILE}: not exported by `robo-asym export`")
        raw = json.loads(extra[METADATA_FILE])
        if raw.get("format") != FORMAT:
            raise ValueError(f"{path} has policy format {raw.get('format')!r}; this robo_asym reads {FORMAT!r}")
        module.eval()
        return cls(module, PolicyMetadata(**raw))

    def reset(self) -> None:
        """Forget the episode so far (call at every episode start)."""
        dtypes = {"uint8": torch.uint8, "float32": torch.float32}
        self._hidden = tuple(torch.zeros(1, *shape, dtype=dtypes[dt]) for shape, dt in self.meta.hidden)
        self._prev = torch.zeros(1, self.meta.action_dim)
        self._first = True

    def preprocess(self, image: np.ndarray, color: str = "rgb") -> np.ndarray:
        """Raw camera frame (H, W, 3) uint8 in RGB or BGR -> the training-time (S, S, 3) RGB image."""
        if color not in ("rgb", "bgr"):
            raise ValueError(f"color must be 'rgb' or 'bgr', got {color!r}")
        image = np.asarray(image)
        if image.ndim != 3 or image.shape[2] != 3:
            raise ValueError(f"image must be (H, W, 3) with 3 colour channels, got shape {image.shape}")
        if image.dtype != np.uint8:
            raise ValueError(f"image must be uint8, got {image.dtype}")
        s = self.meta.image_size
        if image.shape[:2] != (s, s):
            image = cv2.resize(image, (s, s), interpolation=cv2.INTER_AREA)
        if color == "bgr":
            image = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
        return np.ascontiguousarray(image)

    @torch.no_grad()
    def act(self, image: np.ndarray, proprio: np.ndarray, desired_goal: np.ndarray, color: str = "rgb") -> np.ndarray:
        """One control step -> action (4,) in [-1, 1]: gripper displacement (x 5 cm) and finger command."""
        img = self.preprocess(image, color)
        proprio = np.asarray(proprio, dtype=np.float32).reshape(-1)
        goal = np.asarray(desired_goal, dtype=np.float32).reshape(-1)
        if proprio.shape != (self.meta.proprio_dim,):
            raise ValueError(f"proprio must have {self.meta.proprio_dim} values, got {proprio.shape}")
        if goal.shape != (self.meta.goal_dim,):
            raise ValueError(f"desired_goal must have {self.meta.goal_dim} values, got {goal.shape}")
        first = torch.tensor([self._first])
        action, hidden = self.module(
            torch.from_numpy(img)[None], torch.from_numpy(proprio)[None], torch.from_numpy(goal)[None],
            self._prev, self._hidden, first,
        )
        self._hidden = tuple(hidden)
        self._prev = action.clone()
        self._first = False
        return action[0].numpy().astype(np.float32)

    def describe(self) -> dict[str, Any]:
        return dict(self.meta.__dict__)
