"""Run an exported actor in a real robot loop.

    policy = robo_asym.Policy.load("policy.pt")
    policy.reset()                      # at every episode start
    action = policy.act(frame, proprio, goal, color="bgr")   # frame straight from OpenCV

``frame`` may have any size and aspect. The training camera is square, so the frame is first cropped
to a square: by default the centre square (the largest one in the middle of the frame), or the
crop box ``(x, y, width, height)`` in pixels given to ``Policy.load(path, crop=...)`` or recorded at
export (``robo-asym export --crop X,Y,W,H``), which should match the real camera's calibration to
the training view. The crop is then resized to the training resolution with OpenCV (INTER_AREA)
and converted to RGB as in training; it is never squashed.

Bad input raises ``ValueError`` naming it before the network runs: a frame of the wrong shape or
dtype, proprio or goal with the wrong number of values, a non-numeric dtype, or NaN / inf anywhere
in them. A non-finite action is never returned (``RuntimeError``): a NaN never reaches a robot.

A policy trained on a depth camera (``image_kind`` "depth" in its training world, :attr:`Policy.image_kind`)
takes the sensor's depth map instead: float (H, W) metres, holes as 0 or NaN, cropped the same way and
resized with nearest-neighbour sampling (depth is never averaged across an object's edge), then encoded
by ``robo_asym.specs.encode_depth`` with the encoding recorded in the file (``PolicyMetadata.depth``), as the
simulator encoded it in training. The encoded uint8 (S, S, 3) training image (what the simulator's env returns)
is accepted as it is, once checked to be one.

``proprio`` follows robo_asym.specs.PROPRIO_LAYOUT (gripper position, gripper velocity * dt,
finger positions, finger velocities * dt), the goal is the 3-D target. Depends on torch, numpy and OpenCV only.
"""

from __future__ import annotations

import json
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch

METADATA_FILE = "robo_asym.json"
FORMAT = "robo_asym.policy/1"
#: A depth camera's policy (its inputs are depth maps): a format of its own, so that a version of robo_asym from
#: before depth cameras refuses it instead of feeding it colour frames. Colour policies are still written as FORMAT.
DEPTH_FORMAT = "robo_asym.policy/2"
FORMATS = (FORMAT, DEPTH_FORMAT)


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
    crop: list | None = None  # [x, y, width, height] of a camera frame, or None: the centre square
    depth: dict | None = None  # a depth policy's encoding (robo_asym.specs.depth_encoding); None: a colour camera

    def to_json(self) -> str:
        return json.dumps(self.__dict__)


def check_crop(crop: Sequence[int] | None) -> tuple[int, int, int, int] | None:
    """A crop box (x, y, width, height) of whole pixels with a square, positive size; None: the centre square."""
    if crop is None:
        return None
    box = tuple(crop)
    if len(box) != 4 or not all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in box):
        raise ValueError(f"crop must be 4 whole numbers (x, y, width, height), got {crop!r}")
    x, y, w, h = (int(v) for v in box)
    if x < 0 or y < 0 or w < 1 or h < 1 or w != h:
        raise ValueError(f"crop (x, y, width, height) needs x, y >= 0 and a square width == height >= 1 (the "
                         f"training camera is square), got {list(box)}")
    return x, y, w, h


def _finite_vector(name: str, value: Any, size: int) -> np.ndarray:
    """``value`` as float32 (size,), or ValueError naming ``name`` (wrong count, non-numeric, NaN or inf)."""
    arr = np.asarray(value)
    if arr.dtype == object or not (np.issubdtype(arr.dtype, np.number) or arr.dtype == bool):
        raise ValueError(f"{name} must be numbers, got dtype {arr.dtype}")
    arr = arr.astype(np.float32).reshape(-1)
    if arr.shape != (size,):
        raise ValueError(f"{name} must have {size} values, got shape {np.shape(value)}")
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        raise ValueError(f"{name} contains NaN or inf at index {bad.tolist()}: refusing to act on it")
    return arr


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

    def __init__(self, module: torch.jit.ScriptModule, meta: PolicyMetadata, crop: Sequence[int] | None = None) -> None:
        self.module = module
        self.meta = meta
        self.crop = check_crop(crop if crop is not None else meta.crop)
        self._hidden: tuple[torch.Tensor, ...] = ()
        self._prev = torch.zeros(1, meta.action_dim)
        self._first = True
        self.reset()

    @classmethod
    def load(cls, path: str | Path, crop: Sequence[int] | None = None) -> Policy:
        """Load an exported policy; ``crop`` (x, y, width, height) overrides the crop box it was exported with."""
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
        if raw.get("format") not in FORMATS:
            raise ValueError(f"{path} has policy format {raw.get('format')!r}; this robo_asym reads {list(FORMATS)}")
        if (raw.get("env") or {}).get("image_kind", "rgb") == "depth" and not isinstance(raw.get("depth"), dict):
            raise ValueError(f"{path} is a depth camera's policy without its depth encoding: export it again")
        module.eval()
        return cls(module, PolicyMetadata(**raw), crop=crop)

    def reset(self) -> None:
        """Forget the episode so far (call at every episode start)."""
        dtypes = {"uint8": torch.uint8, "float32": torch.float32}
        self._hidden = tuple(torch.zeros(1, *shape, dtype=dtypes[dt]) for shape, dt in self.meta.hidden)
        self._prev = torch.zeros(1, self.meta.action_dim)
        self._first = True

    @property
    def image_kind(self) -> str:
        """What the policy's camera measured in training: "rgb", or "depth" (then :meth:`act` takes a depth map)."""
        return (self.meta.env or {}).get("image_kind", "rgb")

    def _preprocess_depth(self, image: np.ndarray) -> np.ndarray:
        from robo_asym.specs import encode_depth

        s = self.meta.image_size
        if image.dtype == np.uint8 and image.shape == (s, s, 3):  # encoded at the training size (the simulator's)
            valid = image[..., 2]
            if not (np.isin(valid, (0, 255)).all() and not image[valid == 0].any()):
                raise ValueError(f"a uint8 ({s}, {s}, 3) image for this depth policy must be encode_depth's (channel 2 "
                                 "0 or 255, and all channels 0 at a hole); this one is not (a colour frame?): give "
                                 "the depth map in metres, float (H, W)")
            return np.ascontiguousarray(image)
        if image.ndim != 2 or not np.issubdtype(image.dtype, np.floating):
            raise ValueError(f"this policy reads a depth camera: give the depth map in metres, float (H, W) (holes "
                             f"as 0 or NaN), or the encoded uint8 ({s}, {s}, 3) image; got {image.dtype} "
                             f"{image.shape}")
        x, y, w, h = self.crop_box(image.shape[1], image.shape[0])
        depth = np.ascontiguousarray(image[y : y + h, x : x + w], dtype=np.float32)
        if depth.shape != (s, s):
            depth = cv2.resize(depth, (s, s), interpolation=cv2.INTER_NEAREST)
        enc = self.meta.depth  # the encoding the policy was trained with, recorded at export
        return encode_depth(depth, tuple(enc["window"]), tuple(enc["coarse"]), float(enc["max_m"]))

    def preprocess(self, image: np.ndarray, color: str = "rgb") -> np.ndarray:
        """Raw camera frame (H, W, 3) uint8 in RGB or BGR -> the training-time (S, S, 3) RGB image; for a depth
        policy, a depth map float (H, W) in metres -> the encoded (S, S, 3) depth image (``color`` unused)."""
        if color not in ("rgb", "bgr"):
            raise ValueError(f"color must be 'rgb' or 'bgr', got {color!r}")
        image = np.asarray(image)
        if self.image_kind == "depth":
            return self._preprocess_depth(image)
        if image.ndim != 3 or image.shape[2] != 3:
            raise ValueError(f"image must be (H, W, 3) with 3 colour channels (this policy reads a colour camera), "
                             f"got shape {image.shape}")
        if image.dtype != np.uint8:
            raise ValueError(f"image must be uint8, got {image.dtype}")
        x, y, w, h = self.crop_box(image.shape[1], image.shape[0])
        image = image[y : y + h, x : x + w]
        s = self.meta.image_size
        if image.shape[:2] != (s, s):
            image = cv2.resize(image, (s, s), interpolation=cv2.INTER_AREA)
        if color == "bgr":
            image = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
        return np.ascontiguousarray(image)

    def crop_box(self, width: int, height: int) -> tuple[int, int, int, int]:
        """The (x, y, w, h) square taken from a ``width`` x ``height`` frame."""
        if self.crop is None:
            side = min(width, height)
            return (width - side) // 2, (height - side) // 2, side, side
        x, y, w, h = self.crop
        if x + w > width or y + h > height:
            raise ValueError(f"crop box {list(self.crop)} (x, y, width, height) does not fit a {width}x{height} frame")
        return x, y, w, h

    @torch.no_grad()
    def act(self, image: np.ndarray, proprio: np.ndarray, desired_goal: np.ndarray, color: str = "rgb") -> np.ndarray:
        """One control step -> action (4,) in [-1, 1]: gripper displacement (x 5 cm) and finger command."""
        img = self.preprocess(image, color)
        proprio = _finite_vector("proprio", proprio, self.meta.proprio_dim)
        goal = _finite_vector("desired_goal", desired_goal, self.meta.goal_dim)
        first = torch.tensor([self._first])
        action, hidden = self.module(
            torch.from_numpy(img)[None], torch.from_numpy(proprio)[None], torch.from_numpy(goal)[None],
            self._prev, self._hidden, first,
        )
        if not bool(torch.isfinite(action).all()):
            raise RuntimeError(f"the policy produced a non-finite action {action[0].tolist()}; not returned "
                               "(the memory is kept as it was: call reset() before the next episode)")
        self._hidden = tuple(hidden)
        self._prev = action.clone()
        self._first = False
        return action[0].numpy().astype(np.float32)

    def describe(self) -> dict[str, Any]:
        return dict(self.meta.__dict__)
