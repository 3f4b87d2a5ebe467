"""Sample a :class:`DomainSample` per episode, apply it to the compiled model, restore defaults.

One :class:`DomainModder` is bound to one ``MjModel`` (and its env's renderer) at construction;
it snapshots every field it may touch and every ``apply`` starts from that snapshot, so there is
no drift over thousands of resets and :meth:`restore` returns the canonical model bit for bit.

MuJoCo changes that silently do nothing unless one more call is made (../shared/FACTS.md):
- texture pixels: ``mjr_uploadTexture`` on the render context (done through the renderer);
- body mass / inertia: ``mj_setConst`` (the Fetch block is a "simple" body with a precomputed
  mass matrix);
- friction: a contact takes the max of the two geoms' friction, so object, table and fingers
  are scaled together;
- camera and light poses: ``mj_forward`` before rendering (the env's reset does it).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

import mujoco
import numpy as np

from robo_asym.randomisation.splits import GROUPS, TEXTURE_SLOTS, Split
from robo_asym.randomisation.textures import make_texture, sample_colour


class TextureUploader(Protocol):
    def upload_texture(self, texture_id: int) -> None: ...


@dataclass
class DomainSample:
    """One episode's randomisation, as absolute values to write into the model.

    ``summary`` is the flat dict of floats and strings that goes into ``info["domain"]``.
    """

    split: str
    strengths: dict[str, float]
    textures: dict[int, np.ndarray] = field(default_factory=dict)  # texture id -> (h, w, 3) uint8
    mat_rgba: dict[int, np.ndarray] = field(default_factory=dict)  # material id -> (4,)
    light: dict[str, np.ndarray] = field(default_factory=dict)  # light_* field -> full array
    camera: dict[str, np.ndarray] = field(default_factory=dict)  # cam_* field -> row for the camera
    body_mass: dict[int, tuple[float, np.ndarray]] = field(default_factory=dict)  # body -> (mass, inertia)
    geom_friction_scale: float = 1.0
    damping_scale: float = 1.0
    action_gain: float = 1.0
    noise: dict[str, Any] = field(default_factory=dict)  # std, brightness, contrast, gains (3,)
    summary: dict[str, float | str] = field(default_factory=dict)


def _random_unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.standard_normal(3)
    return v / max(float(np.linalg.norm(v)), 1e-12)


def _axis_angle_quat(axis: np.ndarray, angle: float) -> np.ndarray:
    q = np.empty(4)
    mujoco.mju_axisAngle2Quat(q, axis, angle)
    return q


def _mag(rng: np.random.Generator, rng_pair: Any, strength: float) -> float:
    lo, hi = rng_pair
    return float(rng.uniform(lo, hi)) * strength


def _signed(rng: np.random.Generator, rng_pair: Any, strength: float) -> float:
    return _mag(rng, rng_pair, strength) * (1.0 if rng.random() < 0.5 else -1.0)


class DomainModder:
    """Applies domain samples to one model. Construct it once per (model, renderer) pair."""

    _LIGHT_FIELDS = ("light_pos", "light_dir", "light_diffuse", "light_ambient", "light_specular", "light_active")
    _CAM_FIELDS = ("cam_pos", "cam_quat", "cam_fovy")

    def __init__(
        self,
        model: mujoco.MjModel,
        *,
        camera_id: int,
        object_body: str | None,
        friction_geoms: tuple[str, ...],
        uploader: TextureUploader | None = None,
    ) -> None:
        self.model = model
        self.camera_id = camera_id
        self.uploader = uploader
        self.texture_ids = {
            slot: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TEXTURE, name) for slot, name in TEXTURE_SLOTS.items()
        }
        missing = [s for s, i in self.texture_ids.items() if i < 0]
        if missing:
            raise ValueError(f"the model lacks texture slots {missing}")
        self.object_body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, object_body) if object_body else -1
        self.friction_geoms = np.array(
            [g for g in (mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in friction_geoms) if g >= 0],
            dtype=np.int64,
        )
        self._tex_slices = {
            t: slice(int(model.tex_adr[t]), int(model.tex_adr[t] + model.tex_height[t] * model.tex_width[t] * 3))
            for t in self.texture_ids.values()
        }
        self.defaults: dict[str, np.ndarray] = {
            name: np.array(getattr(model, name), copy=True)
            for name in (
                "tex_data",
                "mat_rgba",
                *self._LIGHT_FIELDS,
                *self._CAM_FIELDS,
                "body_mass",
                "body_inertia",
                "geom_friction",
                "dof_damping",
            )
        }
        self._dirty_textures: set[int] = set()
        self._mass_dirty = False

    # ------------------------------------------------------------------ sampling
    def sample(self, split: Split, strengths: Mapping[str, float], rng: np.random.Generator) -> DomainSample:
        """Draw one sample. ``strengths`` maps group -> strength (missing groups: 0, i.e. canonical).

        ``rng`` gives one draw, which seeds an independent stream per group: a group's values then do not
        depend on what the other groups randomise, so changing one group's ranges (``swap_groups``,
        per-group strengths) leaves the others' samples as they were for the same seed.
        """
        root = np.random.SeedSequence(int(rng.integers(2**63)))
        streams = {g: np.random.default_rng(ss) for g, ss in zip(GROUPS, root.spawn(len(GROUPS)))}
        m, d = self.model, self.defaults
        s = DomainSample(split=split.name, strengths={g: float(strengths.get(g, 0.0)) for g in GROUPS})
        summ = s.summary
        summ["split"] = split.name
        for g in GROUPS:
            summ[f"strength/{g}"] = s.strengths[g]

        def active(group: str) -> Mapping[str, Any] | None:
            spec = split.groups.get(group)
            return spec if spec is not None and s.strengths[group] > 0 else None

        if (spec := active("texture")) is not None:
            grng = streams["texture"]
            mix = min(1.0, s.strengths["texture"])
            for slot in spec["slots"]:
                t = self.texture_ids[slot]
                h, w = int(m.tex_height[t]), int(m.tex_width[t])
                family = str(spec["families"][int(grng.integers(len(spec["families"])))])
                c1 = sample_colour(grng, spec["hues"], spec["saturation"], spec["value"])
                c2 = sample_colour(grng, spec["hues"], spec["saturation"], spec["value"])
                tex = make_texture(family, h, w, c1, c2, grng)
                if mix < 1.0:
                    canon = d["tex_data"][self._tex_slices[t]].reshape(h, w, 3).astype(np.float64)
                    tex = np.clip(np.rint((1 - mix) * canon + mix * tex), 0, 255).astype(np.uint8)
                s.textures[t] = tex
                summ[f"texture/{slot}/family"] = family
                summ[f"texture/{slot}/hue"] = float(_hue(c1))
        if (spec := active("colour")) is not None:
            grng = streams["colour"]
            st = s.strengths["colour"]
            for name in spec["materials"]:
                mid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_MATERIAL, name)
                if mid < 0:
                    raise ValueError(f"colour group names unknown material {name!r}")
                amount = min(1.0, _mag(grng, spec["amount"], st))
                colour = sample_colour(grng, spec["hues"], spec["saturation"], spec["value"])
                rgba = d["mat_rgba"][mid].copy()
                rgba[:3] = (1 - amount) * rgba[:3] + amount * colour
                s.mat_rgba[mid] = rgba
                summ[f"colour/{name}/amount"] = amount
        if (spec := active("lighting")) is not None:
            grng = streams["lighting"]
            st = s.strengths["lighting"]
            n = m.nlight
            lo, hi = spec["active"]
            k = int(grng.integers(min(lo, n), min(hi, n) + 1))
            on = np.zeros(n, dtype=np.uint8)
            on[grng.choice(n, size=k, replace=False)] = 1
            pos = d["light_pos"].copy()
            dirs = d["light_dir"].copy()
            for i in range(n):
                pos[i] += _random_unit(grng) * _mag(grng, spec["position"], st)
                q = _axis_angle_quat(_random_unit(grng), np.deg2rad(_mag(grng, spec["direction_deg"], st)))
                v = np.empty(3)
                mujoco.mju_rotVecQuat(v, dirs[i], q)
                dirs[i] = v
            s.light = {"light_pos": pos, "light_dir": dirs, "light_active": on}
            for key in ("diffuse", "ambient", "specular"):
                base = d[f"light_{key}"]
                factors = np.exp(np.array([_signed(grng, spec[key], st) for _ in range(n)]))
                s.light[f"light_{key}"] = np.clip(base * factors[:, None], 0.0, 2.0)
                summ[f"lighting/{key}_scale_mean"] = float(factors.mean())
            summ["lighting/active"] = float(k)
        if (spec := active("camera")) is not None:
            grng = streams["camera"]
            st = s.strengths["camera"]
            c = self.camera_id
            offset = _random_unit(grng) * _mag(grng, spec["position"], st)
            angle = np.deg2rad(_mag(grng, spec["rotation_deg"], st))
            qoff = _axis_angle_quat(_random_unit(grng), angle)
            quat = np.empty(4)
            mujoco.mju_mulQuat(quat, qoff, d["cam_quat"][c])
            dfov = _signed(grng, spec["fovy_deg"], st)
            s.camera = {
                "cam_pos": d["cam_pos"][c] + offset,
                "cam_quat": quat,
                "cam_fovy": np.array(d["cam_fovy"][c] + dfov),
            }
            summ["camera/offset_m"] = float(np.linalg.norm(offset))
            summ["camera/rotation_deg"] = float(np.rad2deg(angle))
            summ["camera/fovy_delta_deg"] = float(dfov)
        if (spec := active("dynamics")) is not None:
            grng = streams["dynamics"]
            st = s.strengths["dynamics"]
            mass_f = float(np.exp(_signed(grng, spec["object_mass"], st)))
            if self.object_body >= 0:
                b = self.object_body
                s.body_mass[b] = (float(d["body_mass"][b] * mass_f), d["body_inertia"][b] * mass_f)
            s.geom_friction_scale = float(np.exp(_signed(grng, spec["friction"], st)))
            s.damping_scale = float(np.exp(_signed(grng, spec["damping"], st)))
            s.action_gain = float(np.exp(_signed(grng, spec["action_gain"], st)))
            summ["dynamics/object_mass_scale"] = mass_f
            summ["dynamics/friction_scale"] = s.geom_friction_scale
            summ["dynamics/damping_scale"] = s.damping_scale
            summ["dynamics/action_gain"] = s.action_gain
        if (spec := active("noise")) is not None:
            grng = streams["noise"]
            st = s.strengths["noise"]
            s.noise = {
                "std": _mag(grng, spec["gaussian_std"], st),
                "brightness": _signed(grng, spec["brightness"], st),
                "contrast": float(np.exp(_signed(grng, spec["contrast"], st))),
                "gains": np.exp(np.array([_signed(grng, spec["colour"], st) for _ in range(3)])),
            }
            summ["noise/std"] = s.noise["std"]
            summ["noise/brightness"] = s.noise["brightness"]
            summ["noise/contrast"] = s.noise["contrast"]
        return s

    # ------------------------------------------------------------------ applying
    def restore(self) -> None:
        """Write every touched field back to its canonical value (exactly)."""
        m, d = self.model, self.defaults
        for t in self._dirty_textures:
            m.tex_data[self._tex_slices[t]] = d["tex_data"][self._tex_slices[t]]
            if self.uploader is not None:
                self.uploader.upload_texture(t)
        self._dirty_textures.clear()
        m.mat_rgba[:] = d["mat_rgba"]
        for name in (*self._LIGHT_FIELDS, *self._CAM_FIELDS, "geom_friction", "dof_damping"):
            getattr(m, name)[:] = d[name]
        if self._mass_dirty:
            m.body_mass[:] = d["body_mass"]
            m.body_inertia[:] = d["body_inertia"]
            self._set_const()
            self._mass_dirty = False

    def apply(self, sample: DomainSample) -> None:
        """Restore the defaults, then write ``sample``. Call ``mj_forward`` afterwards."""
        self.restore()
        m = self.model
        for t, pixels in sample.textures.items():
            m.tex_data[self._tex_slices[t]] = pixels.reshape(-1)
            self._dirty_textures.add(t)
            if self.uploader is not None:
                self.uploader.upload_texture(t)
        for mid, rgba in sample.mat_rgba.items():
            m.mat_rgba[mid] = rgba
        for name, value in sample.light.items():
            getattr(m, name)[:] = value
        for name, value in sample.camera.items():
            getattr(m, name)[self.camera_id] = value
        if sample.geom_friction_scale != 1.0 and len(self.friction_geoms):
            m.geom_friction[self.friction_geoms, 0] = self.defaults["geom_friction"][self.friction_geoms, 0] * (
                sample.geom_friction_scale
            )
        if sample.damping_scale != 1.0:
            m.dof_damping[:] = self.defaults["dof_damping"] * sample.damping_scale
        if sample.body_mass:
            for b, (mass, inertia) in sample.body_mass.items():
                m.body_mass[b] = mass
                m.body_inertia[b] = inertia
            self._mass_dirty = True
            self._set_const()

    def _set_const(self) -> None:
        scratch = mujoco.MjData(self.model) if not hasattr(self, "_scratch") else self._scratch
        self._scratch = scratch
        mujoco.mj_setConst(self.model, scratch)

    def changed_fields(self) -> list[str]:
        """Names of model fields that differ from the canonical snapshot (for tests and debugging)."""
        return [k for k, v in self.defaults.items() if not np.array_equal(getattr(self.model, k), v)]


def _hue(rgb: np.ndarray) -> float:
    import colorsys

    return colorsys.rgb_to_hsv(*[float(x) for x in rgb])[0]


class ImageNoise:
    """One episode's image noise: brightness/contrast/colour jitter as a per-channel lookup table, plus
    Gaussian pixel noise that differs every frame.

    To keep the per-step cost at ~30 us instead of ~250 us (drawing 21k normals per 84x84 frame), the
    Gaussian noise of a frame is a random window into a per-episode bank of ``bank_frames`` frames of
    i.i.d. N(0, std^2) noise (rounded to integers); the window's offset is drawn each frame from the
    episode's generator.
    """

    def __init__(self, noise: Mapping[str, Any], shape: tuple[int, ...], rng: np.random.Generator,
                 bank_frames: int = 8) -> None:
        levels = np.arange(256, dtype=np.float64)[:, None]
        mapped = ((levels - 128.0) * float(noise["contrast"]) + 128.0 + float(noise["brightness"])) * np.asarray(
            noise["gains"], dtype=np.float64
        )
        self.lut = np.clip(np.rint(mapped), 0, 255).astype(np.uint8).reshape(1, 256, 3)
        self.size = int(np.prod(shape))
        self.shape = shape
        self.std = float(noise["std"])
        self.bank = None
        if self.std > 0:
            self.bank = np.rint(rng.standard_normal(self.size * bank_frames) * self.std).astype(np.int16)

    def __call__(self, image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        import cv2

        if image.shape != self.shape:
            raise ValueError(f"image shape {image.shape} != noise shape {self.shape}")
        out = cv2.LUT(image, self.lut)
        if self.bank is None:
            return out
        start = int(rng.integers(0, len(self.bank) - self.size + 1))
        noisy = out.reshape(-1).astype(np.int16)
        noisy += self.bank[start : start + self.size]
        return np.clip(noisy, 0, 255).astype(np.uint8).reshape(self.shape)

