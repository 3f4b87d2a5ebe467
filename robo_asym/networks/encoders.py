"""Pixel encoder, the image augmentations (shift, rotation, zoom and tilt, random convolution) and the MLP builder.

Pixel encoder
    Yarats et al. 2021, "Mastering Visual Continuous Control: Improved Data-Augmented
    Reinforcement Learning" (DrQ-v2): four 3x3 convolutions with 32 channels and ReLU, then a
    trunk ``Linear -> LayerNorm -> tanh``.  DrQ-v2 uses strides (2, 1, 1, 1); on two CPU
    cores that costs ~490 images/s forward+backward at 84x84, so the default here is
    (2, 2, 1, 1) (~1460 images/s, 84 -> 41 -> 20 -> 18 -> 16 spatial) with a small trunk::

        x: uint8 (N, H, W, 3) -> float /255 in [0, 1] -> (N, 3, H, W) [channels_last memory]
        -> conv stack -> (N, C, H', W') -> flatten (N, C*H'*W')
        -> Linear -> LayerNorm -> tanh -> (N, feature_dim)

    ``head="spatial-softmax"`` (Levine, Finn, Darrell & Abbeel 2016, "End-to-End Training of Deep
    Visuomotor Policies"; robomimic's default for image BC) replaces the flatten: each of the C
    channels of the last map ``a_c(i, j)`` becomes the expected image position under its softmax,

        p_c(i, j) = softmax_ij(a_c(i, j) / T),   (x_c, y_c) = sum_ij p_c(i, j) (u_j, v_i)

    with ``u, v`` the pixel-centre coordinates in [-1, 1] and ``T`` a learned temperature (1 at
    start), so the trunk reads 2C numbers that say *where* things are, e.g. the block, the gripper.

    The input stays HWC in memory and is viewed as NCHW with ``channels_last`` strides, which
    is what oneDNN's CPU convolutions are fastest on (measured ~1.8x over contiguous NCHW).

    ``precision = "bfloat16"`` (:func:`set_encoder_precision`) runs the conv stack under
    ``torch.autocast`` in bfloat16 (AMX / AVX512-BF16 on recent x86 CPUs, tensor cores on GPUs);
    the weights stay float32 and so do the trunk, the LayerNorm and everything after the encoder.

Random shift (DrQ)
    Kostrikov et al. 2020, "Image Augmentation Is All You Need" (DrQ) and DrQ-v2: pad the
    image by ``p = 4`` pixels replicating the border, then crop back to ``H x W`` at a random
    integer offset ``(dy, dx) ~ U{0..2p}^2``.  Equivalently, for output pixel ``(i, j)``

        out[i, j] = img[clamp(i + dy - p, 0, H - 1), clamp(j + dx - p, 0, W - 1)],

    which is how it is implemented here: an exact integer gather on the uint8 image, no
    padding buffer and no bilinear ``grid_sample``.  One offset is drawn per leading-batch
    element and shared by every frame along the other leading dims, so a whole history
    ``(B, T, H, W, 3)`` moves together (as the stacked frames of a DrQ frame-stack do).

Random rotation, zoom and tilt
    A camera that sits a few degrees or centimetres away from where it was in training moves,
    rotates and scales the whole picture.  The shift covers the first; :func:`random_affine` adds
    the others: each leading-batch element gets an angle ``theta ~ U(-r, r)`` (degrees) and a
    zoom ``z = exp(u)``, ``u ~ U(-s, s)``, and output pixel ``p = (x, y)`` (in pixels from the image
    centre) reads the input at ``q = R(theta) p / z``, bilinearly, borders replicated.  Shared by every
    frame along the other leading dims, like the shift.  With ``r = s = 0`` nothing is drawn and the
    images come back as they are.

    The tilt (``t`` degrees) turns the virtual camera about an axis in its image plane (pan and tilt,
    which the roll ``theta`` leaves out), about its optical centre.  For a pinhole that is exact: a
    camera turned by ``R`` sees, at output pixel ``q``, what the original camera saw along
    ``R (q / f, 1)``, so the input is read at ``f (d_x, d_y) / d_z`` with ``d = R (q / f, 1)``
    (the homography ``K R K^-1``).  ``f = (H / 2) / tan(fovy / 2)`` is the focal length in pixels
    of a camera with vertical field of view ``fovy`` (``TILT_FOVY_DEG``, the front camera's 45
    degrees).  Each element draws the axis's direction ``phi ~ U(0, 2 pi)`` in the image plane
    (x right, y down, z forward) and the angle ``~ U(0, t)``.  The roll and zoom act first and the
    tilt second, so all three are one turned camera with a changed field of view.  A moved camera
    (the camera group's position offset) is not a homography: only a shift and a tilt approximate it.

Random convolution
    Lee et al. 2020, "Network Randomization: A Simple Technique for Generalization in Deep
    Reinforcement Learning": pass the input through a randomly initialised convolution so that
    the encoder cannot rely on particular colours and textures.  Here each chosen sequence gets its
    own 3x3, 3 -> 3 channel kernel ``W ~ N(0, 2 / (fan_in + fan_out))`` (Glorot normal), shared by
    its frames (borders replicate-padded); the output is rescaled to the mean and standard
    deviation of the sequence's own pixels (so brightness and contrast stay in range), clipped to
    [0, 1] and stored as uint8.  Only the chosen sequences are convolved.  :func:`draw_random_conv`
    and :func:`apply_random_conv` split the draws from the work (SVEA draws every update and
    convolves only when an online network reads the recoloured view).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

from robo_asym.algorithms.kinds import (
    ENCODER_HEADS,
    ENCODER_PRECISIONS,
    MAX_TILT_DEG,
    TILT_FOVY_DEG,
    EncoderHead,
    EncoderPrecision,
)


def mlp(
    in_dim: int,
    hidden: Sequence[int],
    out_dim: int,
    activation: type[nn.Module] = nn.ReLU,
) -> nn.Sequential:
    """``in_dim -> hidden[0] -> ... -> hidden[-1] -> out_dim`` with ``activation`` between.

    No activation after the last layer.  ``(..., in_dim) -> (..., out_dim)``.
    """
    if in_dim <= 0 or out_dim <= 0 or any(h <= 0 for h in hidden):
        raise ValueError(f"MLP sizes must be positive: in={in_dim}, hidden={hidden}, out={out_dim}")
    layers: list[nn.Module] = []
    last = in_dim
    for h in hidden:
        layers += [nn.Linear(last, h), activation()]
        last = h
    layers.append(nn.Linear(last, out_dim))
    return nn.Sequential(*layers)


def conv_output_hw(hw: tuple[int, int], strides: Sequence[int], kernel: int = 3) -> tuple[int, int]:
    """Spatial size after un-padded ``kernel x kernel`` convolutions with ``strides``."""
    h, w = hw
    for s in strides:
        h = (h - kernel) // s + 1
        w = (w - kernel) // s + 1
        if h <= 0 or w <= 0:
            raise ValueError(f"image {hw} is too small for conv strides {tuple(strides)}")
    return h, w


def conv_cell_centres(size: int, strides: Sequence[int], kernel: int = 3) -> Tensor:
    """Where the centre of each cell of the last map of un-padded ``kernel x kernel`` convolutions with ``strides``
    lies in the input, along one axis of ``size`` pixels, in continuous pixel coordinates (pixel ``j`` spans
    ``[j, j + 1)``): cell ``n`` of a layer is centred on input cell ``stride * n + (kernel - 1) / 2``."""
    (n, _) = conv_output_hw((size, size), strides, kernel)
    centre = torch.arange(n, dtype=torch.float64)
    for s in reversed(tuple(strides)):
        centre = s * centre + (kernel - 1) / 2
    return (centre + 0.5).float()


class SpatialSoftmax(nn.Module):
    """``(N, C, H, W)`` feature maps -> ``(N, 2C)`` expected (x, y) positions in [-1, 1], one per channel
    (module docstring), with a learned temperature."""

    def __init__(self, height: int, width: int) -> None:
        super().__init__()
        ys = (torch.arange(height, dtype=torch.float32) + 0.5) / height * 2 - 1
        xs = (torch.arange(width, dtype=torch.float32) + 0.5) / width * 2 - 1
        grid_y, grid_x = torch.meshgrid(ys, xs, indexing="ij")
        self.register_buffer("pos", torch.stack([grid_x.flatten(), grid_y.flatten()], dim=1), persistent=False)
        self.log_temperature = nn.Parameter(torch.zeros(()))

    def forward(self, maps: Tensor) -> Tensor:
        n, c = maps.shape[:2]
        logits = maps.float().flatten(2) * torch.exp(-self.log_temperature)
        return (torch.softmax(logits, dim=-1) @ self.pos).reshape(n, 2 * c)  # (N, C, HW) @ (HW, 2)


class ConvEncoder(nn.Module):
    """DrQ-v2-style CNN: ``uint8 (N, H, W, 3) -> float (N, feature_dim)`` in ``(-1, 1)``.

    Accepts any number of leading dims: ``(..., H, W, 3) -> (..., feature_dim)``.
    """

    def __init__(
        self,
        image_shape: tuple[int, int, int],
        channels: int = 32,
        strides: Sequence[int] = (2, 2, 1, 1),
        feature_dim: int = 64,
        head: EncoderHead = "flatten",
    ) -> None:
        super().__init__()
        if head not in ENCODER_HEADS:
            raise ValueError(f"unknown encoder head {head!r}; valid: {list(ENCODER_HEADS)}")
        if len(image_shape) != 3 or image_shape[2] != 3:
            raise ValueError(f"image_shape must be (H, W, 3), got {image_shape}")
        if channels <= 0 or feature_dim <= 0 or len(strides) == 0:
            raise ValueError(
                f"need channels > 0, feature_dim > 0 and at least one stride, got "
                f"channels={channels}, feature_dim={feature_dim}, strides={tuple(strides)}"
            )
        if any(s not in (1, 2) for s in strides):
            raise ValueError(f"conv strides must each be 1 or 2, got {tuple(strides)}")
        self.image_shape = tuple(int(v) for v in image_shape)
        self.strides = tuple(int(s) for s in strides)
        self.feature_dim = int(feature_dim)
        layers: list[nn.Module] = []
        c_in = 3
        for s in strides:
            # In-place ReLU: the conv output is not needed for backward; saves a full
            # memory pass per layer, which dominates on bandwidth-bound CPUs.
            layers += [nn.Conv2d(c_in, channels, kernel_size=3, stride=s), nn.ReLU(inplace=True)]
            c_in = channels
        self.convs = nn.Sequential(*layers)
        h, w = conv_output_hw(self.image_shape[:2], strides)
        self.head = head
        self.keypoints = SpatialSoftmax(h, w) if head == "spatial-softmax" else None
        self.conv_out_dim = channels * 2 if head == "spatial-softmax" else channels * h * w
        self.trunk = nn.Sequential(
            nn.Linear(self.conv_out_dim, feature_dim), nn.LayerNorm(feature_dim), nn.Tanh()
        )
        self.convs.to(memory_format=torch.channels_last)
        self.precision: EncoderPrecision = "float32"

    def forward(self, image: Tensor) -> Tensor:
        """``uint8 (..., H, W, 3) -> (..., feature_dim)``."""
        if not torch.jit.is_tracing() and tuple(image.shape[-3:]) != self.image_shape:
            raise ValueError(
                f"expected images (..., {self.image_shape}), got {tuple(image.shape)}"
            )
        lead = image.shape[:-3]
        x = self.feature_maps(image.reshape(-1, *self.image_shape))
        x = self.keypoints(x) if self.keypoints is not None else x.flatten(1)
        x = self.trunk(x)
        return x.reshape(*lead, self.feature_dim)

    def feature_maps(self, image: Tensor) -> Tensor:
        """The conv stack's output: ``uint8 (N, H, W, 3) -> float (N, C, H', W')``, before the head and trunk."""
        # (N, H, W, 3) viewed as (N, 3, H, W) with channels_last strides; scale to [0, 1].
        x = image.permute(0, 3, 1, 2).float().mul_(1.0 / 255.0)
        if self.precision == "bfloat16":
            with torch.autocast(device_type=x.device.type, dtype=torch.bfloat16):
                x = self.convs(x)
            return x.float()
        return self.convs(x)


def native_bfloat16(device: torch.device) -> bool | None:
    """Whether ``device`` computes bfloat16 convolutions natively (None: torch cannot tell).

    A CPU needs AVX512-BF16 or AMX (oneDNN's own check): without them oneDNN emulates bfloat16,
    and a push-pixels update is about 10x slower than in float32 (eval/RESULTS.md). A GPU needs
    compute capability 8.0 (Ampere) or newer; older cards emulate it too."""
    try:
        if device.type == "cuda":
            return torch.cuda.get_device_capability(device) >= (8, 0)
        if device.type == "cpu":
            return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError, AssertionError):
        return None
    return None


def set_encoder_precision(module: nn.Module, precision: EncoderPrecision) -> nn.Module:
    """Set the conv-stack precision of every :class:`ConvEncoder` inside ``module``; returns it."""
    if precision not in ENCODER_PRECISIONS:
        raise ValueError(f"unknown encoder precision {precision!r}; valid: {list(ENCODER_PRECISIONS)}")
    for m in module.modules():
        if isinstance(m, ConvEncoder):
            m.precision = precision
    return module


def random_conv(images: Tensor, prob: float, generator: torch.Generator) -> Tensor:
    """Random convolution (Lee et al. 2020) of uint8 ``(B, ..., H, W, 3)`` images.

    Each leading-batch element is transformed with probability ``prob`` by its own random 3x3
    kernel (shared along the other leading dims, e.g. a sequence's frames) and left bit-exact
    otherwise.  Same shape and dtype; all randomness from ``generator``.  The same as
    :func:`apply_random_conv` of :func:`draw_random_conv` (which split the draws from the work).
    """
    _check_rgb_uint8(images)
    return apply_random_conv(images, *draw_random_conv(images.shape[0], prob, generator))


def _check_rgb_uint8(images: Tensor) -> None:
    if images.dim() < 4 or images.shape[-1] != 3 or images.dtype != torch.uint8:
        raise ValueError(f"expected uint8 (B, ..., H, W, 3) images, got {tuple(images.shape)} {images.dtype}")


def draw_random_conv(batch_size: int, prob: float, generator: torch.Generator) -> tuple[Tensor, Tensor]:
    """The draws of :func:`random_conv` for ``batch_size`` sequences, on the generator's device:
    which sequences are recoloured (bool ``(B,)``, each with probability ``prob``) and every
    sequence's kernel ``(B * 3, 3, 3, 3)`` (Glorot normal)."""
    if not 0.0 <= prob <= 1.0:
        raise ValueError(f"prob must be in [0, 1], got {prob}")
    dev = generator.device
    chosen = torch.rand(batch_size, generator=generator, device=dev) < prob
    std = (2.0 / (27 + 27)) ** 0.5
    weight = torch.randn(batch_size * 3, 3, 3, 3, generator=generator, device=dev) * std
    return chosen, weight


def apply_random_conv(images: Tensor, chosen: Tensor, weight: Tensor) -> Tensor:
    """:func:`random_conv` of uint8 ``(B, ..., H, W, 3)`` images with the draws of :func:`draw_random_conv`."""
    _check_rgb_uint8(images)
    b, h, w = images.shape[0], images.shape[-3], images.shape[-2]
    if tuple(chosen.shape) != (b,) or tuple(weight.shape) != (b * 3, 3, 3, 3):
        raise ValueError(f"draws for {tuple(chosen.shape)} sequences do not fit images {tuple(images.shape)}")
    idx = chosen.to(images.device).nonzero().flatten()
    weight = weight.to(images.device)
    n = int(idx.numel())
    if n == 0:
        return images
    # (n, T, H, W, 3) -> (T, n*3, H, W): one grouped convolution applies every chosen sequence's own kernel.
    x = images[idx].reshape(n, -1, h, w, 3).permute(1, 0, 4, 2, 3).reshape(-1, n * 3, h, w).float().div_(255.0)
    kernels = weight.reshape(b, 3, 3, 3, 3)[idx].reshape(n * 3, 3, 3, 3)
    y = torch.nn.functional.conv2d(torch.nn.functional.pad(x, (1, 1, 1, 1), mode="replicate"), kernels, groups=n)
    x5, y5 = x.reshape(-1, n, 3, h, w), y.reshape(-1, n, 3, h, w)
    dims = (0, 2, 3, 4)
    y5 = (y5 - y5.mean(dims, keepdim=True)) / (y5.std(dims, keepdim=True) + 1e-6)
    y5 = (y5 * x5.std(dims, keepdim=True) + x5.mean(dims, keepdim=True)).clamp_(0.0, 1.0)
    out = images.clone()
    out[idx] = y5.mul_(255.0).round_().to(torch.uint8).permute(1, 0, 3, 4, 2).reshape(n, *images.shape[1:])
    return out




def colour_jitter(images: Tensor, strength: float, generator: torch.Generator) -> Tensor:
    """Photometric jitter of uint8 ``(B, ..., H, W, 3)`` images: one draw per leading-batch element (shared along
    the other leading dims, e.g. a sequence's frames, as one episode's light is), aimed at light that is brighter,
    darker, harsher or of another colour than in training.

    With ``s = strength``, each sequence gets a gamma ``exp(U(-s/2, s/2))``, then per-channel gains
    ``exp(U(-s/2, s/2))`` (the light's colour), a brightness factor ``exp(U(-s, s))`` and a contrast factor
    ``exp(U(-s, s))`` about each frame's mean, clipped to [0, 255]. ``strength`` 0 returns ``images`` itself and
    draws nothing. Same shape and dtype; all randomness from ``generator``."""
    if not 0.0 <= strength <= 1.0:
        raise ValueError(f"colour jitter strength must be in [0, 1], got {strength}")
    if strength == 0.0:
        return images
    _check_rgb_uint8(images)
    b = images.shape[0]
    u = torch.rand(b, 6, generator=generator, device=generator.device).to(images.device) * 2.0 - 1.0
    half = 0.5 * strength
    gamma = torch.exp(u[:, 0] * half)
    gains = torch.exp(u[:, 1:4] * half)
    bright = torch.exp(u[:, 4] * strength)
    contrast = torch.exp(u[:, 5] * strength)
    x = images.reshape(b, -1, *images.shape[-3:]).float().div_(255.0)  # (B, T, H, W, 3)
    x = x.pow(gamma.view(b, 1, 1, 1, 1)) * (gains * bright[:, None]).view(b, 1, 1, 1, 3)
    mean = x.mean(dim=(2, 3, 4), keepdim=True)
    x = ((x - mean) * contrast.view(b, 1, 1, 1, 1) + mean).clamp_(0.0, 1.0)
    return x.mul_(255.0).round_().to(torch.uint8).reshape(images.shape)


def _rotation_matrices(axis_angle: Tensor) -> Tensor:
    """``(B, 3)`` rotation vectors (axis times angle, radians) -> ``(B, 3, 3)`` matrices (Rodrigues)."""
    angle = axis_angle.norm(dim=1).clamp_min(1e-12)[:, None, None]
    kx, ky, kz = (axis_angle / angle[:, 0]).unbind(1)
    zero = torch.zeros_like(kx)
    cross = torch.stack([zero, -kz, ky, kz, zero, -kx, -ky, kx, zero], dim=1).reshape(-1, 3, 3)
    eye = torch.eye(3, dtype=axis_angle.dtype, device=axis_angle.device).expand_as(cross)
    return eye + torch.sin(angle) * cross + (1 - torch.cos(angle)) * cross @ cross


def view_grid(h: int, w: int, angle: Tensor, scale: Tensor, tilt: Tensor | None = None,
              fovy_deg: float = TILT_FOVY_DEG) -> Tensor:
    """``(B, H, W, 2)`` ``grid_sample`` grid (``align_corners=False``) of the view in the module docstring.

    Output pixel ``p`` reads the input at ``q = scale * R(angle) p`` (``angle`` in radians, ``scale = 1 / z``,
    both ``(B,)``), then, with ``tilt`` (``(B, 3)`` rotation vectors, radians, in the camera frame x right,
    y down, z forward), at the pinhole projection of ``R(tilt) (q / f, 1)``.  The roll and zoom grid is
    ``affine_grid``'s (so without a tilt the images are those of the earlier rotation-and-zoom code, bit
    for bit); the tilt maps its points on."""
    angle, scale = angle.float(), scale.float()
    cos, sin = torch.cos(angle) * scale, torch.sin(angle) * scale
    # affine_grid works in [-1, 1] coordinates per axis; a rotation in pixels needs the aspect ratio.
    theta = torch.zeros(len(angle), 2, 3, device=angle.device)
    theta[:, 0, 0], theta[:, 0, 1] = cos, -sin * h / w
    theta[:, 1, 0], theta[:, 1, 1] = sin * w / h, cos
    grid = torch.nn.functional.affine_grid(theta, [len(angle), 1, h, w], align_corners=False)
    if tilt is None:
        return grid
    half = torch.tensor([w / 2, h / 2], device=angle.device)
    f = (h / 2) / float(torch.tan(torch.tensor(fovy_deg * torch.pi / 360.0)))
    q = (grid * half).reshape(len(angle), h * w, 2)  # pixels from the centre, x right, y down
    d = torch.cat([q / f, torch.ones_like(q[..., :1])], dim=-1) @ _rotation_matrices(tilt.float()).transpose(1, 2)
    return (f * d[..., :2] / d[..., 2:] / half).reshape(-1, h, w, 2)


def random_affine(images: Tensor, rotate_deg: float, zoom: float, generator: torch.Generator,
                  tilt_deg: float = 0.0) -> Tensor:
    """Random rotation (``U(-rotate_deg, rotate_deg)`` degrees), zoom (``exp(U(-zoom, zoom))``) and tilt
    (``U(0, tilt_deg)`` degrees about a random axis in the image plane) of ``(B, ..., H, W, C)`` images,
    one draw per ``B`` (module docstring).

    uint8 images come back as rounded uint8, float images as float; same shape.  All draws come from
    ``generator`` (angles, then zooms, then, only with a tilt, the axes' directions and the tilt angles),
    and none is made when all three ranges are 0 (or there are no images).  Every frame is resampled
    bilinearly, so a warped frame is slightly smoother than a raw one.
    """
    if not (0.0 <= rotate_deg <= 180.0 and 0.0 <= zoom <= 1.0 and 0.0 <= tilt_deg <= MAX_TILT_DEG):
        raise ValueError(f"need 0 <= rotate_deg <= 180, 0 <= zoom <= 1 and 0 <= tilt_deg <= {MAX_TILT_DEG:g}, "
                         f"got {rotate_deg}, {zoom}, {tilt_deg}")
    if images.dim() < 4:
        raise ValueError(f"expected (B, ..., H, W, C) images, got shape {tuple(images.shape)}")
    if (rotate_deg == 0.0 and zoom == 0.0 and tilt_deg == 0.0) or images.numel() == 0:
        return images
    b, h, w, c = images.shape[0], images.shape[-3], images.shape[-2], images.shape[-1]
    dev = generator.device
    angle = (torch.rand(b, generator=generator, device=dev) * 2 - 1) * (rotate_deg * torch.pi / 180.0)
    scale = torch.exp(-(torch.rand(b, generator=generator, device=dev) * 2 - 1) * zoom)  # 1 / z
    tilt = None
    if tilt_deg > 0.0:
        phi = torch.rand(b, generator=generator, device=dev) * (2 * torch.pi)
        amount = torch.rand(b, generator=generator, device=dev) * (tilt_deg * torch.pi / 180.0)
        tilt = torch.stack([torch.cos(phi), torch.sin(phi), torch.zeros_like(phi)], dim=1) * amount[:, None]
        tilt = tilt.to(images.device)
    grid = view_grid(h, w, angle.to(images.device), scale.to(images.device), tilt)
    frames = images.reshape(b, -1, h, w, c)
    t = frames.shape[1]
    x = frames.reshape(b * t, h, w, c).permute(0, 3, 1, 2).float()
    y = torch.nn.functional.grid_sample(x, grid.repeat_interleave(t, dim=0), mode="bilinear",
                                        padding_mode="border", align_corners=False)
    y = y.permute(0, 2, 3, 1)
    if images.dtype == torch.uint8:
        y = y.round_().clamp_(0, 255).to(torch.uint8)
    return y.to(images.dtype).reshape(images.shape)


def random_shift(images: Tensor, pad: int, generator: torch.Generator) -> Tensor:
    """DrQ random shift of ``(B, ..., H, W, C)`` images (any dtype), one offset per ``B``.

    ``out[b, ..., i, j] = images[b, ..., clamp(i + dy_b - pad), clamp(j + dx_b - pad)]``
    with ``dy_b, dx_b ~ U{0, ..., 2 * pad}`` drawn from ``generator``.  Same shape and dtype.
    :func:`draw_shift` and :func:`apply_shift` are its two halves, for a caller that must move labels too.
    """
    if pad < 0:
        raise ValueError(f"pad must be >= 0, got {pad}")
    if images.dim() < 4:
        raise ValueError(f"expected (B, ..., H, W, C) images, got shape {tuple(images.shape)}")
    if pad == 0:
        return images
    return apply_shift(images, draw_shift(images.shape[0], pad, generator))


def draw_shift(batch: int, pad: int, generator: torch.Generator) -> Tensor:
    """:func:`random_shift`'s offsets ``(batch, 2)`` as ``(dy - pad, dx - pad)``: a point at pixel ``(v, u)`` of
    an image appears at ``(v - dy + pad, u - dx + pad)`` of the shifted one (borders aside)."""
    return torch.randint(0, 2 * pad + 1, (batch, 2), generator=generator, device=generator.device) - pad


def apply_shift(images: Tensor, offsets: Tensor) -> Tensor:
    """Shift ``(B, ..., H, W, C)`` images by :func:`draw_shift`'s ``offsets`` (B, 2), borders replicated."""
    b, h, w = images.shape[0], images.shape[-3], images.shape[-2]
    offsets = offsets.to(images.device)
    rows = (torch.arange(h, device=images.device)[None, :] + offsets[:, :1]).clamp_(0, h - 1)  # (B, H)
    cols = (torch.arange(w, device=images.device)[None, :] + offsets[:, 1:]).clamp_(0, w - 1)  # (B, W)
    out = torch.empty_like(images)
    # A loop over B of two index_selects measured ~5x faster on CPU than one 3-D gather.
    for i in range(b):
        out[i] = images[i].index_select(-3, rows[i]).index_select(-2, cols[i])
    return out
