"""Texture families (procedural and photographic) and colour sampling.

numpy and OpenCV only; every random number comes from the generator the caller passes in, so the same
seed gives the same pixels. Procedural families draw a mask in [0, 1] and blend the two sampled colours
with it (vectorised; well under a millisecond for a 64x64 slot). The ``photo`` family crops real
photographs instead: the shipped set in ``assets/textures/photos/`` (names: :func:`shipped_photos`) or a
folder of the user's own PNG/JPEG images. Photos are read and downsampled once per process (cached by
path), never per reset, and are not tinted here (the colour group's material tint still applies).
"""

from __future__ import annotations

import colorsys
import functools
from collections.abc import Callable, Sequence
from pathlib import Path

import cv2
import numpy as np

#: The procedural families: a mask blending two colours.
PROCEDURAL_FAMILIES: tuple[str, ...] = (
    "solid", "checker", "gradient", "noise", "stripes",
    "perlin", "dots", "bricks", "wood", "marble", "plasma", "voronoi",
)
#: The family whose pixels are crops of real photographs (needs ``photos`` or ``photo_dir``).
PHOTO_FAMILY = "photo"
#: Every family :func:`make_texture` draws.
TEXTURE_FAMILIES: tuple[str, ...] = (*PROCEDURAL_FAMILIES, PHOTO_FAMILY)

#: The shipped photographs (one image file per name; sources and licences in LICENSES.md there).
PHOTO_DIR = Path(__file__).resolve().parents[2] / "assets" / "textures" / "photos"
#: Image files a photo folder may hold (other files are ignored).
PHOTO_EXTENSIONS: tuple[str, ...] = (".png", ".jpg", ".jpeg")
#: Photos are downsampled at load so that their shorter side is at most this many pixels.
PHOTO_MAX_SIDE = 256
#: A photo crop's side, as a fraction of the photo's shorter side.
PHOTO_CROP = (0.35, 1.0)


def sample_colour(
    rng: np.random.Generator,
    hues: Sequence[Sequence[float]],
    saturation: Sequence[float],
    value: Sequence[float],
) -> np.ndarray:
    """An RGB colour in [0, 1]^3 whose hue lies in one of ``hues`` (intervals chosen by length)."""
    widths = np.array([hi - lo for lo, hi in hues], dtype=np.float64)
    probs = widths / widths.sum() if widths.sum() > 0 else np.full(len(hues), 1.0 / len(hues))
    lo, hi = hues[int(rng.choice(len(hues), p=probs))]
    h = rng.uniform(lo, hi)
    s = rng.uniform(*saturation)
    v = rng.uniform(*value)
    return np.array(colorsys.hsv_to_rgb(h, s, v), dtype=np.float64)


# ---------------------------------------------------------------------- procedural masks
def _grid(height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates ``(yy (h, 1), xx (1, w))``, broadcasting to (h, w)."""
    return np.arange(height, dtype=np.float64)[:, None], np.arange(width, dtype=np.float64)[None, :]


def _unit(mask: np.ndarray) -> np.ndarray:
    """Stretch a mask to span exactly [0, 1] (float64)."""
    mask = np.asarray(mask, dtype=np.float64)
    return (mask - mask.min()) / max(float(np.ptp(mask)), 1e-9)


def _fractal(height: int, width: int, rng: np.random.Generator, octaves: int, base: int, gain: float) -> np.ndarray:
    """Multi-octave value noise in [0, 1]: octave ``o`` is a random grid of about ``base * 2**o`` cells
    across the shorter side, upsampled bicubically, weighted ``gain**o``; cells stay square on any slot."""
    side = min(height, width)
    total = np.zeros((height, width), dtype=np.float32)
    amp = 1.0
    for o in range(octaves):
        cells = min(base * 2**o, side)
        gy, gx = max(2, round(cells * height / side) + 1), max(2, round(cells * width / side) + 1)
        coarse = rng.random((gy, gx), dtype=np.float32)
        total += amp * cv2.resize(coarse, (width, height), interpolation=cv2.INTER_CUBIC)
        amp *= gain
    return _unit(total)


def _solid(height: int, width: int, rng: np.random.Generator) -> np.ndarray:
    return np.zeros((height, width))


def _checker(height: int, width: int, rng: np.random.Generator) -> np.ndarray:
    yy, xx = _grid(height, width)
    cell = max(1, width // int(rng.integers(2, 9)))
    return ((xx // cell + yy // cell) % 2).astype(np.float64)


def _gradient(height: int, width: int, rng: np.random.Generator) -> np.ndarray:
    yy, xx = _grid(height, width)
    theta = rng.uniform(0.0, 2.0 * np.pi)
    proj = np.cos(theta) * xx / max(width - 1, 1) + np.sin(theta) * yy / max(height - 1, 1)
    return _unit(np.broadcast_to(proj, (height, width)))


def _noise(height: int, width: int, rng: np.random.Generator) -> np.ndarray:
    g = int(rng.integers(3, 12))
    coarse = rng.random((g, g), dtype=np.float64).astype(np.float32)
    return cv2.resize(coarse, (width, height), interpolation=cv2.INTER_LINEAR).astype(np.float64)


def _stripes(height: int, width: int, rng: np.random.Generator) -> np.ndarray:
    yy, xx = _grid(height, width)
    theta = rng.uniform(0.0, np.pi)
    period = rng.uniform(4.0, 16.0)
    proj = np.cos(theta) * xx + np.sin(theta) * yy
    return ((proj // (period / 2.0)) % 2).astype(np.float64)


def _perlin(height: int, width: int, rng: np.random.Generator) -> np.ndarray:
    octaves, base = int(rng.integers(3, 6)), int(rng.integers(2, 5))
    return _fractal(height, width, rng, octaves, base, gain=float(rng.uniform(0.4, 0.65)))


def _dots(height: int, width: int, rng: np.random.Generator) -> np.ndarray:
    """Round dots (colour 2) on a square grid, every other row shifted by half a cell or not."""
    yy, xx = _grid(height, width)
    cell = min(height, width) / int(rng.integers(3, 9))
    radius = rng.uniform(0.2, 0.45) * cell
    shift = 0.5 * cell * float(rng.random() < 0.5)
    x = xx + (np.floor(yy / cell) % 2) * shift
    d = np.hypot(x % cell - cell / 2, yy % cell - cell / 2)
    return np.clip(radius + 0.5 - d, 0.0, 1.0)  # one pixel of anti-aliasing


def _bricks(height: int, width: int, rng: np.random.Generator) -> np.ndarray:
    """Running-bond bricks (colour 1, each a little towards colour 2) in mortar (colour 2)."""
    yy, xx = _grid(height, width)
    rows = int(rng.integers(3, 9))
    bh = min(height, width) / rows
    bw = bh * rng.uniform(1.5, 3.0)
    mortar = rng.uniform(0.5, 1.5)  # half the joint width, pixels
    r = np.floor(yy / bh)
    x = xx + (r % 2) * (bw / 2)
    c = np.floor(x / bw)
    u, v = x - c * bw, yy - r * bh
    edge = np.minimum(np.minimum(u, bw - u), np.minimum(v, bh - v))
    joint = np.clip(mortar + 0.5 - edge, 0.0, 1.0)
    tone = rng.uniform(0.0, 0.35, size=(int(np.ceil(height / bh)) + 1, int(np.ceil(width / bw)) + 2))
    brick = tone[r.astype(np.intp), c.astype(np.intp)]
    return brick * (1.0 - joint) + joint


def _wood(height: int, width: int, rng: np.random.Generator) -> np.ndarray:
    """Growth rings: elongated distance from a centre (often off the slot), warped by smooth noise."""
    yy, xx = _grid(height, width)
    side = min(height, width)
    cx, cy = rng.uniform(-0.5, 1.5) * width, rng.uniform(-0.5, 1.5) * height
    theta = rng.uniform(0.0, np.pi)
    stretch, rings, warp = rng.uniform(2.0, 6.0), rng.uniform(3.0, 10.0), rng.uniform(0.2, 0.8)
    sharp = rng.uniform(1.0, 3.0)
    dx, dy = xx - cx, yy - cy
    along, across = dx * np.cos(theta) + dy * np.sin(theta), -dx * np.sin(theta) + dy * np.cos(theta)
    r = np.hypot(along / stretch, across) / side * rings + warp * _fractal(height, width, rng, 2, 2, 0.5)
    return (0.5 + 0.5 * np.cos(2.0 * np.pi * r)) ** sharp


def _marble(height: int, width: int, rng: np.random.Generator) -> np.ndarray:
    """Thin veins (colour 2): the zeros of a sine across the slot, displaced by turbulence."""
    yy, xx = _grid(height, width)
    side = min(height, width)
    theta = rng.uniform(0.0, np.pi)
    periods, amp, thin = rng.uniform(1.0, 3.5), rng.uniform(2.0, 6.0), rng.uniform(0.15, 0.4)
    turb = _fractal(height, width, rng, 4, 2, 0.55)
    phase = np.pi * periods * (xx * np.cos(theta) + yy * np.sin(theta)) / side + amp * turb
    return 1.0 - np.abs(np.sin(phase)) ** thin


def _plasma(height: int, width: int, rng: np.random.Generator) -> np.ndarray:
    """The demo-scene plasma: a sine of a sum of plane and circular waves (colour bands)."""
    yy, xx = _grid(height, width)
    side = min(height, width)
    theta = rng.uniform(0.0, 2.0 * np.pi, 3)
    freq = rng.uniform(0.5, 2.5, 4) * 2.0 * np.pi / side
    phase = rng.uniform(0.0, 2.0 * np.pi, 4)
    cx, cy = rng.uniform(0.0, width), rng.uniform(0.0, height)
    v = sum(np.sin(freq[i] * (xx * np.cos(theta[i]) + yy * np.sin(theta[i])) + phase[i]) for i in range(3))
    v = v + np.sin(freq[3] * np.hypot(xx - cx, yy - cy) + phase[3])
    return 0.5 + 0.5 * np.sin(np.pi * v * rng.uniform(0.5, 1.0))


def _voronoi(height: int, width: int, rng: np.random.Generator) -> np.ndarray:
    """Cells around random sites, each its own mix of the two colours, with borders in colour 2."""
    yy, xx = _grid(height, width)
    k = int(rng.integers(6, 25))
    sites = rng.random((k, 2)) * (height, width)
    tone = rng.uniform(0.0, 0.7, k)
    border = rng.uniform(0.8, 2.0)
    d2 = np.square(yy[..., None] - sites[:, 0]) + np.square(xx[..., None] - sites[:, 1])
    nearest = d2.argmin(axis=-1)
    f1 = np.sqrt(np.take_along_axis(d2, nearest[..., None], axis=-1)[..., 0])
    np.put_along_axis(d2, nearest[..., None], np.inf, axis=-1)
    edge = np.clip(border + 0.5 - (np.sqrt(d2.min(axis=-1)) - f1), 0.0, 1.0)
    return tone[nearest] * (1.0 - edge) + edge


_MASKS: dict[str, Callable[[int, int, np.random.Generator], np.ndarray]] = {
    "solid": _solid, "checker": _checker, "gradient": _gradient, "noise": _noise, "stripes": _stripes,
    "perlin": _perlin, "dots": _dots, "bricks": _bricks, "wood": _wood, "marble": _marble,
    "plasma": _plasma, "voronoi": _voronoi,
}
assert tuple(_MASKS) == PROCEDURAL_FAMILIES


def make_texture(
    family: str,
    height: int,
    width: int,
    c1: np.ndarray,
    c2: np.ndarray,
    rng: np.random.Generator,
    photos: Sequence[np.ndarray] = (),
) -> np.ndarray:
    """A (height, width, 3) uint8 texture of one family.

    - ``solid``: one colour;
    - ``checker``: two colours in square cells (2 to 8 per side);
    - ``gradient``: a linear ramp between two colours in a random direction;
    - ``noise``: smooth value noise (a random coarse grid upsampled bilinearly);
    - ``stripes``: two-colour stripes of random width and angle;
    - ``perlin``: fractal value noise (3 to 5 octaves, bicubic);
    - ``dots``: polka dots on a square or staggered grid;
    - ``bricks``: running-bond bricks with mortar joints, each brick's shade a little different;
    - ``wood``: warped, elongated growth rings;
    - ``marble``: thin turbulent veins;
    - ``plasma``: sine bands of summed plane and circular waves;
    - ``voronoi``: cells around random sites with borders;
    - ``photo``: a random crop of one of ``photos`` (see :func:`photo_texture`; the colours are unused).
    """
    if family == PHOTO_FAMILY:
        if not photos:
            raise ValueError("texture family 'photo' needs photos (a split's 'photos' or 'photo_dir')")
        return photo_texture(photos, height, width, rng)
    if family not in _MASKS:
        raise ValueError(f"unknown texture family {family!r}; valid: {list(TEXTURE_FAMILIES)}")
    m = _MASKS[family](height, width, rng)[..., None]
    img = (1.0 - m) * c1 + m * c2
    return np.clip(np.rint(img * 255.0), 0, 255).astype(np.uint8)


# ---------------------------------------------------------------------- photographs
def _crop(photo: np.ndarray, height: int, width: int, rng: np.random.Generator) -> np.ndarray:
    """A random crop of ``photo`` with the tile's aspect, resized to it, maybe flipped and turned."""
    ph, pw = photo.shape[:2]
    scale = rng.uniform(*PHOTO_CROP) * min(ph / height, pw / width)
    ch, cw = max(1, min(ph, round(height * scale))), max(1, min(pw, round(width * scale)))
    y0, x0 = int(rng.integers(ph - ch + 1)), int(rng.integers(pw - cw + 1))
    flip = bool(rng.random() < 0.5)
    turns = int(rng.integers(4)) if height == width else 2 * int(rng.integers(2))
    tile = cv2.resize(photo[y0:y0 + ch, x0:x0 + cw], (width, height), interpolation=cv2.INTER_AREA)
    if flip:
        tile = tile[:, ::-1]
    return np.ascontiguousarray(np.rot90(tile, turns))


def photo_texture(photos: Sequence[np.ndarray], height: int, width: int, rng: np.random.Generator) -> np.ndarray:
    """A (height, width, 3) uint8 texture cut from real photographs (RGB uint8 arrays).

    A slot whose long side is a whole multiple of its short one (the skybox: six 32x32 faces stacked) gets
    one square crop per face; any other slot one crop of its own aspect. Each crop: a random photo, a side of
    35-100% of the photo's shorter side, a random place, a random horizontal flip and a random turn by
    multiples of 90 degrees (180 on non-square tiles), resized with area averaging.
    """
    side, long = min(height, width), max(height, width)
    n = long // side if long % side == 0 else 1
    th, tw = (height // n, width) if height >= width else (height, width // n)
    tiles = [_crop(photos[int(rng.integers(len(photos)))], th, tw, rng) for _ in range(n)]
    return np.concatenate(tiles, axis=0 if height >= width else 1)


def _image_files(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in PHOTO_EXTENSIONS)


@functools.cache
def _read_photo(path: str) -> np.ndarray:
    """One image file as RGB uint8, shorter side at most :data:`PHOTO_MAX_SIDE` (read once per process)."""
    img = cv2.imread(path, cv2.IMREAD_COLOR)  # grey images come back with 3 equal channels
    if img is None or img.size == 0:
        raise ValueError(f"cannot read image file {path} (not a PNG/JPEG image OpenCV can decode)")
    scale = PHOTO_MAX_SIDE / min(img.shape[:2])
    if scale < 1.0:
        size = (max(1, round(img.shape[1] * scale)), max(1, round(img.shape[0] * scale)))
        img = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
    out = np.ascontiguousarray(img[:, :, ::-1])
    out.setflags(write=False)
    return out


@functools.lru_cache(maxsize=1)
def _shipped_files() -> dict[str, Path]:
    return {p.stem: p for p in _image_files(PHOTO_DIR)} if PHOTO_DIR.is_dir() else {}


def shipped_photos() -> tuple[str, ...]:
    """Names of the shipped photographs (file stems in :data:`PHOTO_DIR`)."""
    return tuple(_shipped_files())


def load_shipped_photos(names: Sequence[str]) -> tuple[np.ndarray, ...]:
    """The named shipped photographs; ValueError for an unknown name (listing the shipped ones)."""
    files = _shipped_files()
    bad = [n for n in names if n not in files]
    if bad:
        raise ValueError(f"unknown photo {bad}; valid: {sorted(files)}")
    return tuple(_read_photo(str(files[n])) for n in names)


@functools.cache
def _read_folder(folder: str) -> tuple[np.ndarray, ...]:
    path = Path(folder)
    if not path.is_dir():
        raise ValueError(f"photo folder {folder} does not exist or is not a folder")
    files = _image_files(path)
    if not files:
        raise ValueError(f"photo folder {folder} holds no images (expected files ending {list(PHOTO_EXTENSIONS)})")
    return tuple(_read_photo(str(f)) for f in files)


def load_photo_dir(folder: str | Path) -> tuple[np.ndarray, ...]:
    """Every PNG/JPEG image in ``folder`` (sorted by file name), read once per process and path.

    ValueError for a missing folder, a folder without images, or an image file OpenCV cannot read (named).
    """
    return _read_folder(str(Path(folder).expanduser().resolve()))
