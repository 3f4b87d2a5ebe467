"""The env configuration: one frozen object that says which world an episode runs in.

Every option of a randomised Fetch env is declared here once, validated once (before any MuJoCo
work), and passed whole: ``robo_asym.make``, ``FetchEnv``, the training loop's env workers, the
in-run evaluation and ``robo-asym eval`` all take an :class:`EnvConfig`. A run saves it in its
config, so evaluation defaults to the world the run was trained in and says so.

Seeds are not part of it: a seed picks episodes within the world (the caller passes it to
``reset``), while the config picks the world.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

OBS_MODES: tuple[str, ...] = ("pixels", "state", "percept")
#: EnvConfig fields that perturb ``percept`` (obs_mode percept only; see :meth:`EnvConfig.check_percept_error`).
PERCEPT_ERROR_FIELDS: tuple[str, ...] = ("percept_bias_cm", "percept_noise_cm")


def _finite_at_least_zero(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class EnvConfig:
    """A randomised Fetch world: task, camera, randomisation and observation rules."""

    task: str = "push"
    """Fetch task: reach, push, peek_push or pick_and_place."""
    image_size: int = 84
    """Actor camera resolution (square, pixels)."""
    camera: str = "front"
    """Actor camera: front, side or wrist."""
    camera_fovy: float | None = None
    """The actor camera's vertical field of view in degrees before randomisation (None: the scene's own,
    front 45, side 55). A narrower view frames the workspace tighter, so the block covers more pixels;
    the camera group's fovy offsets are added to it."""
    image_kind: str = "rgb"
    """What the actor's camera measures: rgb (colour), or depth (an RGB-D sensor's depth map, which
    textures, colours and lights do not change; encoded as uint8 (H, W, 3) by
    :func:`robo_asym.specs.encode_depth`, and the noise group's pixel noise becomes depth noise)."""
    randomization: str = "train"
    """Randomisation split (a registered name; library callers may also pass a Split or a dict spec)."""
    strength: float = 1.0
    """Scale of every randomisation range (0: the canonical scene)."""
    group_strength: Mapping[str, float] = field(default_factory=dict)
    """Per-group factors on top of `strength`, e.g. {"camera": 0.5} (missing groups: 1)."""
    groups: tuple[str, ...] | None = None
    """Groups to randomise (None: every group the split names)."""
    flicker: float = 0.0
    """Probability per step that the actor's image is blanked (partial observability)."""
    percept_bias_cm: float = 0.0
    """obs_mode percept only: a fixed error on the block's position in ``percept`` for the whole episode,
    this many cm in a direction drawn per episode in the table plane (what a shifted camera or a biased
    detector gives a perception module). The reward, the critic's state and the auxiliary targets keep
    the true position. 0: perfect perception."""
    percept_noise_cm: float = 0.0
    """obs_mode percept only: fresh Gaussian error on the block's position in ``percept`` at every step,
    this standard deviation per axis in cm (a perception module's frame-to-frame jitter). 0: none."""
    obs_mode: str = "pixels"
    """pixels (image + proprio + goals + state), state (no image) or percept (no image; ``percept``, what a
    perfect perception module would read off the image: tasks with an object only). Training derives it
    from the agent."""

    def __post_init__(self) -> None:
        from robo_asym.envs.tasks import get_task
        from robo_asym.randomisation import GROUPS, Split, get_split

        get_task(self.task)
        if not isinstance(self.randomization, (str, Split, Mapping)):
            raise ValueError(f"randomization must be a split name, a Split or a dict spec, got {self.randomization!r}")
        get_split(self.randomization)
        if self.obs_mode not in OBS_MODES:
            raise ValueError(f"unknown obs_mode {self.obs_mode!r}; valid: {list(OBS_MODES)}")
        if self.obs_mode == "percept":
            from robo_asym.specs import percept_layout

            task = get_task(self.task)
            percept_layout(task.has_object, task.peek is not None)  # reach: a clear error
        size = self.image_size
        if isinstance(size, bool) or not isinstance(size, int) or not 16 <= size <= 1024:
            raise ValueError(f"image_size must be a whole number in 16..1024, got {size!r}")
        self._check_camera()
        flicker = self.flicker
        if isinstance(flicker, bool) or not isinstance(flicker, (int, float)) or not 0.0 <= flicker <= 1.0:
            raise ValueError(f"flicker must be a probability in [0, 1], got {flicker!r}")
        object.__setattr__(self, "flicker", float(flicker))
        object.__setattr__(self, "strength", _finite_at_least_zero("strength", self.strength))
        for name in PERCEPT_ERROR_FIELDS:
            object.__setattr__(self, name, _finite_at_least_zero(name, getattr(self, name)))
        if self.groups is not None:
            if isinstance(self.groups, str) or not isinstance(self.groups, Sequence):
                raise ValueError(f"groups must be a list of group names or None, got {self.groups!r}")
            bad = [g for g in self.groups if g not in GROUPS]
            if bad:
                raise ValueError(f"unknown randomisation group(s) {bad}; valid: {list(GROUPS)}")
            object.__setattr__(self, "groups", tuple(self.groups))
        if not isinstance(self.group_strength, Mapping):
            raise ValueError(f"group_strength must map group names to numbers, got {self.group_strength!r}")
        bad = [g for g in self.group_strength if g not in GROUPS]
        if bad:
            raise ValueError(f"unknown randomisation group(s) {bad} in group_strength; valid: {list(GROUPS)}")
        object.__setattr__(self, "group_strength", {
            g: _finite_at_least_zero(f"group_strength[{g!r}]", v) for g, v in self.group_strength.items()
        })

    def _check_camera(self) -> None:
        from robo_asym.rendering.renderer import CAMERAS

        if self.camera not in CAMERAS:
            raise ValueError(f"unknown camera {self.camera!r}; valid: {sorted(CAMERAS)}")
        from robo_asym.specs import IMAGE_KINDS

        if self.image_kind not in IMAGE_KINDS:
            raise ValueError(f"unknown image_kind {self.image_kind!r}; valid: {list(IMAGE_KINDS)}")
        if self.image_kind == "depth":
            from robo_asym.specs import depth_window

            depth_window(self.camera)  # every camera has its window; a new camera must be given one
        fovy = self.camera_fovy
        if fovy is not None:
            if isinstance(fovy, bool) or not isinstance(fovy, (int, float)) or not 10.0 <= fovy <= 120.0:
                raise ValueError(f"camera_fovy must be None (the scene's field of view) or degrees in [10, 120], "
                                 f"got {fovy!r}")
            object.__setattr__(self, "camera_fovy", float(fovy))

    # ------------------------------------------------------------------ derived
    def check_percept_error(self, reader: str, remedy: str = "use a percept actor (--actor recurrent-percept, "
                            "or a *-percept preset)") -> None:
        """ValueError when a percept error is set but ``obs['percept']`` is not what the actor reads, so the
        error would silently do nothing. ``reader`` names who would have read it and ``remedy`` the other
        way out than setting the errors to 0, for the message."""
        for name in PERCEPT_ERROR_FIELDS:
            if getattr(self, name) and self.obs_mode != "percept":
                raise ValueError(f"{name} perturbs obs['percept'], which {reader} does not read "
                                 f"(obs_mode {self.obs_mode!r}); {remedy + ' or ' if remedy else ''}set {name} to 0")

    @property
    def split(self):
        """The validated :class:`~robo_asym.randomisation.Split`."""
        from robo_asym.randomisation import get_split

        return get_split(self.randomization)

    @property
    def split_name(self) -> str:
        return self.split.name

    def strengths(self) -> dict[str, float]:
        """Group -> effective strength (``strength`` x ``group_strength``; 0 for disabled groups)."""
        from robo_asym.randomisation import GROUPS

        enabled = GROUPS if self.groups is None else self.groups
        return {g: (self.strength * self.group_strength.get(g, 1.0) if g in enabled else 0.0) for g in GROUPS}

    def replace(self, **changes: Any) -> EnvConfig:
        """A copy with ``changes`` (validated again)."""
        return dataclasses.replace(self, **changes)

    # ------------------------------------------------------------------ (de)serialisation
    def to_dict(self) -> dict[str, Any]:
        """Plain JSON. A split given as a Split or a dict is stored as its full spec."""
        from robo_asym.randomisation import Split, get_split

        rand: Any = self.randomization
        if isinstance(rand, (Split, Mapping)):
            rand = get_split(rand).to_dict()
        # camera_fovy, a depth image and the percept errors only when set, so that configs without them stay
        # readable by versions before them
        fovy = {} if self.camera_fovy is None else {"camera_fovy": self.camera_fovy}
        if self.image_kind != "rgb":
            fovy["image_kind"] = self.image_kind
        fovy.update({k: getattr(self, k) for k in PERCEPT_ERROR_FIELDS if getattr(self, k)})
        return {
            "task": self.task, "image_size": self.image_size, "camera": self.camera, **fovy, "randomization": rand,
            "strength": self.strength, "group_strength": dict(self.group_strength),
            "groups": None if self.groups is None else list(self.groups), "flicker": self.flicker,
            "obs_mode": self.obs_mode,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> EnvConfig:
        """Inverse of :meth:`to_dict`; unknown keys raise ``ValueError`` naming the valid ones."""
        names = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(d) - set(names))
        if unknown:
            raise ValueError(f"unknown EnvConfig field(s) {unknown}; valid: {names}")
        return cls(**dict(d))
