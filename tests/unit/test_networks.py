"""Unit tests for robo_asym.networks: normalisers, CNN + random shift, recurrent cores, actors, critics."""

from __future__ import annotations

import ast
import pathlib

import numpy as np
import pytest
import torch
from torch import nn

from robo_asym.networks import (
    ACTOR_CLASSES,
    ACTOR_KINDS,
    CRITIC_KINDS,
    CRITIC_READS,
    PIXEL_ACTOR_KINDS,
    TILT_FOVY_DEG,
    ConvEncoder,
    Critic,
    ExportedPixelActor,
    FrameStackPixelActor,
    HistoryEncoder,
    RecurrentCore,
    RecurrentPixelActor,
    RunningNormalizer,
    SequenceActor,
    SequenceInputs,
    SpatialSoftmax,
    StateActor,
    apply_random_conv,
    colour_jitter,
    conv_output_hw,
    draw_random_conv,
    init_weights_,
    mlp,
    random_affine,
    random_conv,
    random_shift,
)

HW = (32, 32, 3)


def gen(seed: int = 0) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def images(shape: tuple[int, ...], seed: int = 0) -> torch.Tensor:
    return torch.randint(0, 256, shape, dtype=torch.uint8, generator=gen(seed))


# ----------------------------------------------------------------------------- imports


@pytest.mark.parametrize("package", ["networks", "algorithms"])
def test_no_simulator_or_viewer_imports(package: str) -> None:
    """The learning core must not import mujoco, gymnasium or rerun (checked statically)."""
    root = pathlib.Path(__file__).resolve().parents[2] / "robo_asym" / package
    files = sorted(root.glob("*.py"))
    assert files
    banned = {"mujoco", "gymnasium", "rerun"}
    for f in files:
        for node in ast.walk(ast.parse(f.read_text())):
            names: list[str] = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            for n in names:
                assert n.split(".")[0] not in banned, f"{f.name} imports {n}"
                if n.startswith("robo_asym."):
                    # geometry, like specs, is numpy only (its own test checks it)
                    allowed = {"specs", "geometry", "networks", "algorithms", "_lazy"}
                    assert n.split(".")[1] in allowed, f"{f.name} imports {n}"


# ----------------------------------------------------------------------------- normaliser


def test_normalizer_matches_numpy_over_several_updates() -> None:
    rng = np.random.default_rng(0)
    data = [rng.normal(3.0, 2.0, size=(n, 4)).astype(np.float32) for n in (5, 17, 1, 40)]
    norm = RunningNormalizer(4, clip=100.0, eps=1e-6)
    for d in data:
        norm.update(d)
    allx = np.concatenate(data).astype(np.float64)
    np.testing.assert_allclose(norm.mean.numpy(), allx.mean(0), rtol=1e-10)
    np.testing.assert_allclose(norm.std_f32.numpy(), allx.std(0), rtol=1e-5)
    x = torch.tensor(allx[:3], dtype=torch.float32)
    expect = (allx[:3] - allx.mean(0)) / allx.std(0)
    np.testing.assert_allclose(norm(x).numpy(), expect, rtol=1e-4, atol=1e-5)


def test_normalizer_clip_eps_and_identity_before_update() -> None:
    norm = RunningNormalizer(2, clip=5.0, eps=0.01)
    x = torch.tensor([[1.0, -20.0]])
    assert torch.equal(norm(x), torch.tensor([[1.0, -5.0]]))  # identity + clip
    norm.update(np.ones((10, 2)))  # zero variance -> std floored at eps
    assert torch.allclose(norm.std_f32, torch.full((2,), 0.01))
    assert torch.allclose(norm(torch.tensor([[1.02, 0.0]])), torch.tensor([[2.0, -5.0]]), atol=1e-4)


def test_normalizer_state_dict_roundtrip_and_errors() -> None:
    a = RunningNormalizer(3)
    a.update(np.random.default_rng(1).normal(size=(20, 3)))
    b = RunningNormalizer(3)
    b.load_state_dict(a.state_dict())
    x = torch.randn(4, 3, generator=gen())
    assert torch.equal(a(x), b(x))
    with pytest.raises(ValueError, match="non-finite"):
        a.update(np.array([[np.nan, 0.0, 0.0]]))
    with pytest.raises(ValueError, match=r"\(\.\.\., 3\)"):
        a.update(np.zeros((2, 4)))
    with pytest.raises(ValueError):
        RunningNormalizer(0)


# ----------------------------------------------------------------------------- encoder


def test_conv_encoder_shapes_range_and_validation() -> None:
    enc = init_weights_(ConvEncoder(HW, channels=8, strides=(2, 2, 1, 1), feature_dim=16), gen())
    out = enc(images((2, 3, *HW)))
    assert out.shape == (2, 3, 16)
    assert out.abs().max() < 1.0  # tanh trunk
    assert conv_output_hw((84, 84), (2, 2, 1, 1)) == (16, 16)
    assert conv_output_hw((84, 84), (2, 1, 1, 1)) == (35, 35)
    with pytest.raises(ValueError, match="expected images"):
        enc(images((2, 16, 16, 3)))
    with pytest.raises(ValueError, match="strides"):
        ConvEncoder(HW, strides=(3, 1))
    with pytest.raises(ValueError, match="too small"):
        ConvEncoder((8, 8, 3), strides=(2, 2, 2, 2))


def test_spatial_softmax_gives_each_channel_the_position_of_its_peak() -> None:
    """Levine et al. 2016's soft-argmax: a channel with one strong peak reads out that pixel's centre in [-1, 1]."""
    keypoints = init_weights_(SpatialSoftmax(5, 8), gen())
    maps = torch.zeros(2, 3, 5, 8)
    for n, c, i, j in ((0, 0, 0, 0), (0, 1, 4, 7), (0, 2, 2, 3), (1, 0, 1, 6), (1, 1, 3, 1), (1, 2, 0, 5)):
        maps[n, c, i, j] = 50.0
    out = keypoints(maps).reshape(2, 3, 2)  # (x, y) per channel
    for n, c, i, j in ((0, 0, 0, 0), (0, 1, 4, 7), (0, 2, 2, 3), (1, 0, 1, 6), (1, 1, 3, 1), (1, 2, 0, 5)):
        want = torch.tensor([(j + 0.5) / 8 * 2 - 1, (i + 0.5) / 5 * 2 - 1])
        assert torch.allclose(out[n, c], want, atol=1e-4), (n, c)
    flat = keypoints(torch.zeros(1, 1, 5, 8))  # no peak: the centre of the image
    assert torch.allclose(flat, torch.zeros(1, 2), atol=1e-6)
    with torch.no_grad():  # a hotter temperature spreads the softmax: the readout moves to the centre
        keypoints.log_temperature.fill_(5.0)
    assert keypoints(maps).abs().max() < out.abs().max()


def test_conv_encoder_spatial_softmax_head_reads_two_numbers_per_channel() -> None:
    enc = ConvEncoder(HW, channels=8, strides=(2, 2, 1, 1), feature_dim=16, head="spatial-softmax")
    init_weights_(enc, gen())
    assert enc.conv_out_dim == 16 and enc.trunk[0].in_features == 16
    out = enc(images((2, 3, *HW)))
    assert out.shape == (2, 3, 16) and out.abs().max() < 1.0
    img = images((3, *HW))
    x = img.permute(0, 3, 1, 2).float() / 255.0
    assert torch.allclose(enc(img), enc.trunk(enc.keypoints(enc.convs(x))), atol=1e-6)
    with pytest.raises(ValueError, match="valid: \\['flatten', 'spatial-softmax'\\]"):
        ConvEncoder(HW, head="keypoints")  # type: ignore[arg-type]


def test_conv_encoder_scales_pixels_to_unit_range() -> None:
    """uint8 255 must act like 1.0: compare against a float reference of the same weights."""
    enc = init_weights_(ConvEncoder(HW, channels=4, strides=(2, 2), feature_dim=8), gen())
    img = images((3, *HW))
    x = img.permute(0, 3, 1, 2).float() / 255.0
    ref = enc.trunk(enc.convs(x).flatten(1))
    assert torch.allclose(enc(img), ref, atol=1e-6)


def test_random_shift_is_an_integer_replicate_pad_crop_shared_over_time() -> None:
    pad = 4
    x = images((5, 3, 12, 10, 3))
    out = random_shift(x, pad, gen(3))
    assert out.shape == x.shape and out.dtype == torch.uint8
    xp = np.pad(x.numpy(), ((0, 0), (0, 0), (pad, pad), (pad, pad), (0, 0)), mode="edge")
    moved = 0
    for b in range(5):
        hits = [
            (dy, dx)
            for dy in range(2 * pad + 1)
            for dx in range(2 * pad + 1)
            if np.array_equal(out[b].numpy(), xp[b, :, dy : dy + 12, dx : dx + 10])
        ]
        assert hits, f"sequence {b} is not a crop of the padded images (one shift for all frames)"
        moved += (pad, pad) not in hits
    assert moved > 0
    assert torch.equal(random_shift(x, pad, gen(3)), out)  # generator-determined
    assert not torch.equal(random_shift(x, pad, gen(4)), out)
    assert random_shift(x, 0, gen(3)) is x
    with pytest.raises(ValueError):
        random_shift(x, -1, gen())


def _bright_spot_centre(img: np.ndarray) -> np.ndarray:
    """(row, col) centroid, relative to the image centre, of an (H, W, C) image's bright pixels."""
    w = img[..., 0].astype(np.float64)
    rows, cols = np.indices(w.shape)
    h_, w_ = w.shape
    return np.array([(w * rows).sum() / w.sum() - (h_ - 1) / 2, (w * cols).sum() / w.sum() - (w_ - 1) / 2])


def test_random_affine_rotates_and_zooms_about_the_centre_with_its_drawn_values() -> None:
    # One bright 3x3 blob up and right of the centre of a 41x61 image (not square: the rotation is in
    # pixels, not in the [-1, 1] coordinates of each axis), the same in every frame.
    x = torch.zeros(6, 2, 41, 61, 3, dtype=torch.uint8)
    x[:, :, 9:12, 41:44] = 255  # centre (row -10, col +12) from the image centre
    rot, zoom = 30.0, 0.3
    out = random_affine(x, rot, zoom, gen(5))
    assert out.shape == x.shape and out.dtype == torch.uint8
    assert torch.equal(out[:, 0], out[:, 1])  # one draw per sequence, shared by its frames
    g = gen(5)  # the documented draws: angles, then zooms
    angle = ((torch.rand(6, generator=g) * 2 - 1) * rot).numpy()
    z = torch.exp((torch.rand(6, generator=g) * 2 - 1) * zoom).numpy()
    assert np.ptp(angle) > 10 and np.ptp(z) > 0.15
    for b in range(6):
        # output pixel p = (x, y) = (col, row) reads the input at R(angle) p / z, so the blob at
        # c = (12, -10) lands at z R(-angle) c = z (12 cos a - 10 sin a, -12 sin a - 10 cos a)
        a = np.deg2rad(angle[b])
        expected = z[b] * np.array([-12.0 * np.sin(a) - 10.0 * np.cos(a), 12.0 * np.cos(a) - 10.0 * np.sin(a)])
        assert np.allclose(_bright_spot_centre(out[b, 0].numpy()), expected, atol=0.6), b
    assert torch.equal(random_affine(x, rot, zoom, gen(5)), out)  # generator-determined
    assert not torch.equal(random_affine(x, rot, zoom, gen(6)), out)
    floats = random_affine(x.float(), rot, zoom, gen(5))
    assert floats.dtype == torch.float32 and torch.equal(floats.round().to(torch.uint8), out)


def test_random_affine_tilt_moves_the_view_centre_by_the_drawn_pan_and_tilt() -> None:
    # A blob at the centre of a 63x63 image: a camera turned by angle a about the in-plane axis
    # (cos phi, sin phi, 0) sees it at f tan(a) (-sin phi, cos phi) (x right, y down), f the focal length
    # of a 45-degree view. Rotation and zoom off: their draws are still made, first (documented order).
    x = torch.zeros(8, 2, 63, 63, 3, dtype=torch.uint8)
    x[:, :, 30:33, 30:33] = 255
    tilt = 12.0
    out = random_affine(x, 0.0, 0.0, gen(3), tilt_deg=tilt)
    assert out.shape == x.shape and torch.equal(out[:, 0], out[:, 1])
    g = gen(3)
    torch.rand(8, generator=g), torch.rand(8, generator=g)  # the angles and zooms
    phi = (torch.rand(8, generator=g) * 2 * np.pi).numpy()
    a = (torch.rand(8, generator=g) * np.deg2rad(tilt)).numpy()
    f = 31.5 / np.tan(np.deg2rad(TILT_FOVY_DEG / 2))
    assert np.ptp(a) > np.deg2rad(5)
    for b in range(8):
        col, row = f * np.tan(a[b]) * np.array([-np.sin(phi[b]), np.cos(phi[b])])
        assert np.allclose(_bright_spot_centre(out[b, 0].numpy()), [row, col], atol=0.6), b
    assert torch.equal(random_affine(x, 0.0, 0.0, gen(3), tilt_deg=tilt), out)
    # without a tilt only the angles and zooms are drawn, and the images are those of the rotation-and-zoom
    # warp written with affine_grid (as before the tilt existed), bit for bit
    g = gen(4)
    plain = random_affine(x, 10.0, 0.1, g)
    ref_gen = gen(4)
    angle = (torch.rand(8, generator=ref_gen) * 2 - 1) * np.deg2rad(10.0)
    scale = torch.exp(-(torch.rand(8, generator=ref_gen) * 2 - 1) * 0.1)
    assert torch.equal(g.get_state(), ref_gen.get_state())
    h, w = x.shape[-3:-1]
    theta = torch.zeros(8, 2, 3)
    theta[:, 0, 0], theta[:, 0, 1] = torch.cos(angle) * scale, -torch.sin(angle) * scale * h / w
    theta[:, 1, 0], theta[:, 1, 1] = torch.sin(angle) * scale * w / h, torch.cos(angle) * scale
    frames = x.reshape(16, h, w, 3).permute(0, 3, 1, 2).float()
    grid = torch.nn.functional.affine_grid(theta.repeat_interleave(2, dim=0), [16, 3, h, w], align_corners=False)
    ref = torch.nn.functional.grid_sample(frames, grid, mode="bilinear", padding_mode="border", align_corners=False)
    ref = ref.permute(0, 2, 3, 1).round().clamp(0, 255).to(torch.uint8).reshape(x.shape)
    assert torch.equal(plain, ref)
    with pytest.raises(ValueError, match="tilt_deg"):
        random_affine(x, 0.0, 0.0, gen(), tilt_deg=31.0)


def test_random_affine_off_returns_the_images_and_draws_nothing() -> None:
    x = images((3, 8, 8, 3))
    g = gen(1)
    assert random_affine(x, 0.0, 0.0, g) is x
    assert torch.equal(torch.rand(4, generator=g), torch.rand(4, generator=gen(1)))
    for bad in ((-1.0, 0.0), (0.0, -0.1), (181.0, 0.0), (0.0, 1.5)):
        with pytest.raises(ValueError):
            random_affine(x, *bad, gen())
    with pytest.raises(ValueError):
        random_affine(x[0], 5.0, 0.0, gen())


def test_random_conv_recolours_whole_sequences_and_keeps_the_rest_exact() -> None:
    x = images((6, 4, 12, 10, 3))
    x[:, 1] = x[:, 0]  # two identical frames in every sequence
    out = random_conv(x, 0.5, gen(1))
    assert out.shape == x.shape and out.dtype == torch.uint8
    changed = [not torch.equal(out[b], x[b]) for b in range(6)]
    assert any(changed) and not all(changed)  # about half the sequences, the others bit-exact
    for b in range(6):
        assert torch.equal(out[b, 0], out[b, 1])  # one kernel per sequence, shared by its frames
    for b in (b for b in range(6) if changed[b]):  # brightness stays about the sequence's own
        assert abs(out[b].float().mean() - x[b].float().mean()) < 20
    # a constant-colour scene stays one colour (no dark borders), but a random one
    flat = torch.full((2, 1, 8, 8, 3), 100, dtype=torch.uint8)
    flat[:, :, :, :, 0] = 200
    recol = random_conv(flat, 1.0, gen(2))
    assert (recol.reshape(2, -1, 3) == recol.reshape(2, -1, 3)[:, :1]).all()
    assert torch.equal(random_conv(x, 0.5, gen(1)), out)  # generator-determined
    assert not torch.equal(random_conv(x, 1.0, gen(3)), random_conv(x, 1.0, gen(4)))
    assert torch.equal(random_conv(x, 0.0, gen(1)), x)
    with pytest.raises(ValueError, match="prob"):
        random_conv(x, 1.5, gen())
    with pytest.raises(ValueError, match="uint8"):
        random_conv(x.float(), 0.5, gen())


def test_random_conv_is_its_draws_then_their_application() -> None:
    x = images((5, 3, 12, 10, 3))
    g = gen(7)
    chosen, weight = draw_random_conv(5, 0.5, g)
    assert chosen.shape == (5,) and chosen.dtype == torch.bool and weight.shape == (15, 3, 3, 3)
    g_ref = gen(7)
    assert torch.equal(apply_random_conv(x, chosen, weight), random_conv(x, 0.5, g_ref))
    assert torch.equal(g.get_state(), g_ref.get_state())  # the same draws, nothing else
    # the draws do not depend on the images: a sequence's first frames get what the whole sequence gets
    assert torch.equal(apply_random_conv(x[:, :2], chosen, weight)[~chosen], x[~chosen, :2])
    with pytest.raises(ValueError, match="do not fit"):
        apply_random_conv(x[:4], chosen, weight)
    with pytest.raises(ValueError, match="prob"):
        draw_random_conv(5, -0.1, gen())


def test_colour_jitter_relights_whole_sequences_within_its_strength() -> None:
    x = images((8, 3, 12, 10, 3))
    x[:, 1] = x[:, 0]  # two identical frames in every sequence
    out = colour_jitter(x, 0.4, gen(1))
    assert out.shape == x.shape and out.dtype == torch.uint8
    for b in range(8):
        assert not torch.equal(out[b], x[b])  # every sequence is relit (unlike random_conv's coin)
        assert torch.equal(out[b, 0], out[b, 1])  # one draw per sequence, shared by its frames
    assert torch.equal(colour_jitter(x, 0.4, gen(1)), out)  # generator-determined
    assert not torch.equal(colour_jitter(x, 0.4, gen(2)), out)
    # a grey frame takes the light's colour (channel gains, spread further by the contrast about the frame's mean)
    grey = torch.full((64, 1, 4, 4, 3), 100, dtype=torch.uint8)
    lit = colour_jitter(grey, 0.4, gen(3)).float().reshape(64, -1, 3)
    assert (lit == lit[:, :1]).all()  # still one colour over the frame: nothing spatial
    ratio = lit[:, 0].max(-1).values / lit[:, 0].min(-1).values
    assert 1.05 < ratio.max() < 2.0
    level = lit[:, 0].mean(-1) / 100.0  # gamma, gains and brightness: within their ranges, both ways
    assert level.min() < 0.9 and level.max() > 1.1
    assert level.min() >= np.exp(-0.4 * 1.5) * (100 / 255) ** (np.exp(0.2) - 1) * 0.98
    # contrast about the frame's mean: a two-level frame's spread changes, its mean nearly not (no clipping)
    two = torch.full((64, 1, 4, 4, 3), 90, dtype=torch.uint8)
    two[:, :, :2] = 110
    spread = colour_jitter(two, 0.4, gen(4)).float()
    gap = (spread[:, :, :2].mean((1, 2, 3, 4)) - spread[:, :, 2:].mean((1, 2, 3, 4))) / 20.0
    assert gap.min() < 0.8 and gap.max() > 1.25
    g = gen(5)
    assert colour_jitter(x, 0.0, g) is x
    assert torch.equal(g.get_state(), gen(5).get_state())  # off: no draws, so older runs replay exactly
    for bad in (-0.1, 1.5):
        with pytest.raises(ValueError, match="strength"):
            colour_jitter(x, bad, gen())
    with pytest.raises(ValueError, match="uint8"):
        colour_jitter(x.float(), 0.4, gen())


def test_mlp_and_init_weights_are_deterministic_and_complete() -> None:
    a = init_weights_(mlp(5, (7,), 2), gen(1))
    b = init_weights_(mlp(5, (7,), 2), gen(1))
    c = init_weights_(mlp(5, (7,), 2), gen(2))
    for pa, pb in zip(a.parameters(), b.parameters()):
        assert torch.equal(pa, pb)
    assert not torch.equal(a[0].weight, c[0].weight)
    with pytest.raises(ValueError, match="no deterministic initialiser"):
        init_weights_(nn.Sequential(nn.Embedding(3, 2)), gen())
    with pytest.raises(ValueError):
        mlp(0, (4,), 2)


# ----------------------------------------------------------------------------- recurrent core


@pytest.mark.parametrize("kind", ["gru", "lstm"])
def test_recurrent_core_sequence_equals_steps_and_resets(kind: str) -> None:
    core = init_weights_(RecurrentCore(kind, 6, 5), gen())
    x = torch.randn(3, 7, 6, generator=gen(1))
    first = torch.zeros(3, 7, dtype=torch.bool)
    first[:, 0] = True
    first[1, 4] = True
    out, final = core(x, core.initial_state(3), first)
    assert out.shape == (3, 7, 5) and len(final) == core.num_state_tensors
    # step by step with the same state carried along
    state = core.initial_state(3)
    for t in range(7):
        o, state = core(x[:, t : t + 1], state, first[:, t : t + 1])
        assert torch.allclose(o[:, 0], out[:, t], atol=1e-6)
    # reset at t=4 in row 1: equals a fresh start from t=4 on
    fresh, _ = core(x[1:2, 4:], core.initial_state(1), first[1:2, 4:])
    assert torch.allclose(fresh, out[1:2, 4:], atol=1e-6)
    # without the reset the outputs differ (the reset actually does something)
    assert not torch.allclose(out[0, 4:], core(x[0:1, 4:], core.initial_state(1), first[0:1, 4:])[0][0])
    # a garbage incoming state is ignored when first is True
    junk = tuple(torch.full_like(s, 3.0) for s in core.initial_state(3))
    out2, _ = core(x, junk, first)
    assert torch.allclose(out2, out)


def test_recurrent_core_validation() -> None:
    with pytest.raises(ValueError, match=r"\('gru', 'lstm'\)"):
        RecurrentCore("rnn", 3, 3)
    core = RecurrentCore("gru", 3, 4)
    with pytest.raises(ValueError):
        core(torch.zeros(2, 5, 4), core.initial_state(2), torch.zeros(2, 5, dtype=torch.bool))
    with pytest.raises(ValueError):
        core(torch.zeros(2, 5, 3), core.initial_state(2), torch.zeros(2, 4, dtype=torch.bool))


# ----------------------------------------------------------------------------- actors


def small_pixel_actor(kind: str, core: str = "gru") -> nn.Module:
    common = dict(encoder_channels=4, encoder_strides=(2, 2), feature_dim=8, mlp_hidden=(16,))
    if kind == "recurrent":
        actor = RecurrentPixelActor(HW, 10, 3, 4, core=core, rnn_hidden_dim=12, **common)
    else:
        actor = FrameStackPixelActor(HW, 10, 3, 4, frame_stack=3, **common)
    return init_weights_(actor, gen(7))


def seq_inputs(b: int, t: int, seed: int = 0) -> dict[str, torch.Tensor]:
    g = gen(seed)
    first = torch.zeros(b, t, dtype=torch.bool)
    first[:, 0] = True
    return {
        "image": images((b, t, *HW), seed),
        "proprio": torch.randn(b, t, 10, generator=g),
        "desired_goal": torch.randn(b, 1, 3, generator=g).expand(b, t, 3).contiguous(),
        "prev_action": torch.rand(b, t, 4, generator=g) * 2 - 1,
        "first": first,
    }


def call(actor: nn.Module, inp: dict[str, torch.Tensor], hidden: tuple, sl: slice = slice(None)):
    return actor(
        inp["image"][:, sl], inp["proprio"][:, sl], inp["desired_goal"][:, sl],
        inp["prev_action"][:, sl], hidden, inp["first"][:, sl],
    )


@pytest.mark.parametrize("kind,core", [("recurrent", "gru"), ("recurrent", "lstm"), ("frame-stack", "gru")])
def test_pixel_actor_sequence_equals_step_by_step(kind: str, core: str) -> None:
    actor = small_pixel_actor(kind, core)
    inp = seq_inputs(2, 6)
    inp["first"][1, 3] = True
    with torch.no_grad():
        full = call(actor, inp, actor.initial_hidden(2))
        assert full.action.shape == (2, 6, 4) and full.features.shape == (2, 6, 8)
        assert full.action.abs().max() <= 1.0
        hidden = actor.initial_hidden(2)
        for t in range(6):
            step = call(actor, inp, hidden, slice(t, t + 1))
            hidden = step.hidden
            assert torch.allclose(step.action[:, 0], full.action[:, t], atol=1e-5)
        # split in two segments (burn-in style) gives the same answer too
        a = call(actor, inp, actor.initial_hidden(2), slice(0, 2))
        b = call(actor, inp, a.hidden, slice(2, 6))
        assert torch.allclose(b.action, full.action[:, 2:], atol=1e-5)


def test_frame_stack_repeats_first_frame_and_forgets_older_frames() -> None:
    actor = small_pixel_actor("frame-stack")
    inp = seq_inputs(1, 6)
    inp["first"][0, 3] = True
    with torch.no_grad():
        full = call(actor, inp, actor.initial_hidden(1)).action
        # An episode starting at t=3 behaves as a fresh episode (frames 0..2 forgotten).
        fresh = call(actor, inp, actor.initial_hidden(1), slice(3, 6)).action
        assert torch.allclose(full[:, 3:], fresh, atol=1e-6)
        # At step 0 the stack is k copies of the first frame: feeding the frame k times
        # (no reset in between, zero prev action) must give the same action.
        rep = {k: v[:, :1].repeat(1, 3, *([1] * (v.dim() - 2))) for k, v in inp.items()}
        rep["first"] = torch.tensor([[True, False, False]])
        rep["prev_action"] = torch.zeros(1, 3, 4)
        rep_out = call(actor, rep, actor.initial_hidden(1)).action
        assert torch.allclose(rep_out[:, 2], full[:, 0], atol=1e-6)
        # k = 3: the action at t=5 depends on frame 3 but not on frame 2 (before the reset),
        # and at t=2 on frame 0 (in the window) ...
        changed = {k: v.clone() for k, v in inp.items()}
        changed["image"][0, 2] = 255 - changed["image"][0, 2]
        out2 = call(actor, changed, actor.initial_hidden(1)).action
        assert torch.allclose(out2[:, 3:], full[:, 3:])
        assert not torch.allclose(out2[:, 2], full[:, 2])
        changed = {k: v.clone() for k, v in inp.items()}
        changed["image"][0, 0] = 255 - changed["image"][0, 0]
        out3 = call(actor, changed, actor.initial_hidden(1)).action
        assert not torch.allclose(out3[:, 2], full[:, 2])


def test_recurrent_actor_remembers_earlier_frames() -> None:
    actor = small_pixel_actor("recurrent")
    inp = seq_inputs(1, 4)
    other = {k: v.clone() for k, v in inp.items()}
    other["image"][0, :3] = 255 - other["image"][0, :3]  # same last frame, different history
    with torch.no_grad():
        a = call(actor, inp, actor.initial_hidden(1)).action[0, -1]
        b = call(actor, other, actor.initial_hidden(1)).action[0, -1]
    assert not torch.allclose(a, b, atol=1e-4)


def test_actor_prev_action_is_zeroed_at_first() -> None:
    actor = small_pixel_actor("recurrent")
    inp = seq_inputs(1, 2)
    other = {k: v.clone() for k, v in inp.items()}
    other["prev_action"][0, 0] = -other["prev_action"][0, 0]
    with torch.no_grad():
        assert torch.equal(call(actor, inp, actor.initial_hidden(1)).action[:, 0],
                           call(actor, other, actor.initial_hidden(1)).action[:, 0])
        other["prev_action"][0, 1] = -other["prev_action"][0, 1]
        assert not torch.allclose(call(actor, inp, actor.initial_hidden(1)).action[:, 1],
                                  call(actor, other, actor.initial_hidden(1)).action[:, 1])


def test_pixel_actor_signature_has_no_privileged_arguments() -> None:
    import inspect

    for cls in (RecurrentPixelActor, FrameStackPixelActor, ExportedPixelActor):
        params = list(inspect.signature(cls.forward).parameters)[1:]
        assert params == ["image", "proprio", "desired_goal", "prev_action", "hidden", "first"]
    assert list(inspect.signature(StateActor.forward).parameters)[1:] == ["state", "desired_goal", "hidden", "first"]


@pytest.mark.parametrize("kind", ["recurrent", "frame-stack"])
def test_actor_kinds_read_their_own_inputs_from_a_prepared_sequence(kind: str) -> None:
    """SequenceActor: a pixel actor reads (image, proprio, goal, prev action), never the state."""
    inp = seq_inputs(2, 4)
    state = torch.randn(2, 4, 25, generator=gen(3))
    seq = SequenceInputs(inp["image"], inp["proprio"], inp["desired_goal"], state, inp["prev_action"], inp["first"])
    actor = small_pixel_actor(kind)
    assert isinstance(actor, SequenceActor) and actor.reads_image and not actor.reads_state
    read = actor.read_inputs(seq)
    assert len(read) == 4 and all(x is y for x, y in zip(read, (seq.image, seq.proprio, seq.goal, seq.prev_action)))
    assert actor.buffered_frames == (2 if kind == "frame-stack" else 0)
    with torch.no_grad():
        ran = actor.run(seq.window(1, 4), actor.initial_hidden(2)).action
        called = call(actor, inp, actor.initial_hidden(2), slice(1, 4)).action
    assert torch.equal(ran, called)
    obs = {"image": inp["image"][:, 0].numpy(), "proprio": inp["proprio"][:, 0].numpy(),
           "desired_goal": inp["desired_goal"][:, 0].numpy(), "state": state[:, 0].numpy()}
    assert set(actor.select_obs(obs)) == {"image", "proprio", "desired_goal"}
    oracle = init_weights_(StateActor(25, 3, 4, (16,)), gen())
    assert oracle.reads_state and not oracle.reads_image
    assert all(x is y for x, y in zip(oracle.read_inputs(seq), (seq.state, seq.goal), strict=True))
    assert set(oracle.select_obs(obs)) == {"state", "desired_goal"}
    with pytest.raises(ValueError, match="needs state"):
        oracle.read_inputs(seq._replace(state=None))
    with pytest.raises(ValueError, match="needs image"):
        actor.read_inputs(seq._replace(image=None))


def test_kind_tables_cover_every_kind() -> None:
    assert set(ACTOR_CLASSES) == set(ACTOR_KINDS) and PIXEL_ACTOR_KINDS == ("recurrent", "frame-stack")
    assert set(CRITIC_READS) == set(CRITIC_KINDS)
    for kind, reads in CRITIC_READS.items():
        hist = HistoryEncoder(HW, 10, 4, "gru", 8, encoder_channels=4, encoder_strides=(2, 2), feature_dim=8)
        critic = Critic(kind, 1, 25, 3, 4, (16,), hist if reads.history else None)
        assert critic.uses_state == reads.state and (critic.history is not None) == reads.history


def test_state_actor_shapes() -> None:
    actor = init_weights_(StateActor(25, 3, 4, (16,)), gen())
    out = actor(torch.randn(2, 5, 25), torch.randn(2, 5, 3), (), torch.zeros(2, 5, dtype=torch.bool))
    assert out.action.shape == (2, 5, 4) and out.hidden == () and out.features is None


# ----------------------------------------------------------------------------- critics


def test_critic_kinds_inputs_and_validation() -> None:
    s, g, a = torch.randn(2, 5, 25), torch.randn(2, 5, 3), torch.randn(2, 5, 4)
    state_q = init_weights_(Critic("state", 2, 25, 3, 4, (16,)), gen())
    assert state_q(None, s, g, a).shape == (2, 5, 2)
    assert state_q.in_dim == 25 + 3 + 4
    with pytest.raises(ValueError, match="takes no history"):
        state_q(torch.randn(2, 5, 8), s, g, a)
    hist = HistoryEncoder(HW, 10, 4, "gru", 8, encoder_channels=4, encoder_strides=(2, 2), feature_dim=8)
    hq = init_weights_(Critic("history", 1, 25, 3, 4, (16,), hist), gen())
    c, _ = hist(images((2, 5, *HW)), torch.randn(2, 5, 10), a, hist.initial_state(2),
                torch.zeros(2, 5, dtype=torch.bool))
    assert c.shape == (2, 5, 8)
    assert hq(c, None, g, a).shape == (2, 5, 1)
    with pytest.raises(ValueError, match="takes no state"):
        hq(c, s, g, a)
    hs = Critic("history-state", 2, 25, 3, 4, (16,), hist)
    with pytest.raises(ValueError, match="needs the state"):
        hs(c, None, g, a)
    with pytest.raises(ValueError, match=r"choose one of \('state', 'history-state', 'history'\)"):
        Critic("pixels", 2, 25, 3, 4)
    with pytest.raises(ValueError):
        Critic("history", 2, 25, 3, 4)  # no history encoder
    shared = HistoryEncoder(None, 10, 4, "lstm", 8, feature_dim=8)
    with pytest.raises(ValueError, match="shared image features"):
        shared(images((2, 5, *HW)), torch.randn(2, 5, 10), a, shared.initial_state(2),
               torch.zeros(2, 5, dtype=torch.bool))
