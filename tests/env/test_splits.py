"""Splits: the shipped splits' roles and disjointness, the texture families, photo textures, the split registry."""

import json
import re

import cv2
import numpy as np
import pytest

import robo_asym
from robo_asym.randomisation import (
    PHOTO_DIR,
    PROCEDURAL_FAMILIES,
    available_splits,
    get_split,
    load_splits,
    register_split,
    shipped_photos,
    shipped_splits,
    splits,
    unregister_split,
)
from robo_asym.randomisation.textures import load_photo_dir, load_shipped_photos, make_texture, photo_texture

NEW_FAMILIES = ("perlin", "dots", "bricks", "wood", "marble", "plasma", "voronoi")
#: (group, parameter) pairs whose heldout magnitudes must lie beyond train's (and val's inside train's)
BEYOND = [("camera", "position"), ("camera", "rotation_deg"), ("camera", "fovy_deg"),
          ("lighting", "position"), ("lighting", "direction_deg"),
          ("lighting", "diffuse"), ("lighting", "ambient"), ("lighting", "specular")]
PHOTOS = ("astronaut", "brick", "camera", "chelsea", "clock", "coffee", "grass", "gravel", "hubble_deep_field",
          "rocket")
RED, BLUE = np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])


def texture(split):
    return get_split(split).groups.get("texture", {})


def families(split):
    """Every texture family the split draws, in any group (texture, and distractors' own textures)."""
    return {f for entry in get_split(split).groups.values() for f in entry.get("families", ())}


def photos(split):
    tex = texture(split)
    return set(tex.get("photos", ())) | ({tex["photo_dir"]} if "photo_dir" in tex else set())


def photo_entry(**extra):
    """A texture entry drawing only the photo family on the table (plus ``extra``)."""
    return {"slots": ["table"], "families": ["photo"], "hues": [[0.0, 1.0]], "saturation": [0.2, 0.9],
            "value": [0.3, 0.95], **extra}


@pytest.fixture
def fresh_registry(monkeypatch):
    """An empty split registry, as in a new process (the shipped splits load on the first call)."""
    monkeypatch.setattr(splits, "_REGISTRY", {})
    monkeypatch.setattr(splits, "_SHIPPED", {})


def write_png(path, colour, size=(40, 30)):
    img = np.zeros((*size, 3), np.uint8)
    img[:] = colour[::-1]  # OpenCV writes BGR
    assert cv2.imwrite(str(path), img)


# ---------------------------------------------------------------------- the shipped splits
def test_shipped_splits_and_roles():
    assert set(shipped_splits()) == {"none", "train", "val", "heldout", "heldout-photo"}
    assert get_split("none").groups == {}
    train = texture("train")
    assert train["hues"] == [[0.0, 1.0]] and get_split("train").groups["colour"]["hues"] == [[0.0, 1.0]]
    assert {"solid", "checker", "noise"} <= families("train") and len(families("train") & set(NEW_FAMILIES)) >= 3
    assert {"gradient", "stripes"} <= families("heldout") and len(families("heldout")) >= 3
    assert texture("heldout-photo")["families"] == ["photo"] and photos("heldout-photo") == set(PHOTOS)
    assert texture("heldout-photo")["slots"] == ["table", "floor", "skybox"]
    for group in ("colour", "lighting", "camera"):  # heldout-photo changes only the textures
        assert get_split("heldout-photo").groups[group] == get_split("train").groups[group], group


def test_train_shares_no_family_or_photo_with_any_other_split():
    others = ("val", "heldout", "heldout-photo")
    for split in others:
        assert not families("train") & families(split), split
        assert not photos("train") & photos(split), split
    assert not families("val") & (families("heldout") | families("heldout-photo"))
    for split in ("none", "train", "val", "heldout"):
        assert not photos("heldout-photo") & photos(split), split
        assert "photo" not in families(split), split


@pytest.mark.parametrize(("group", "param"), BEYOND)
def test_heldout_offsets_lie_beyond_train_and_val_inside(group, param):
    train, held, val = (get_split(s).groups[group][param] for s in ("train", "heldout", "val"))
    assert held[0] >= train[1], (group, param, held, train)
    assert train[0] <= val[0] <= val[1] <= train[1], (group, param, val, train)


# ---------------------------------------------------------------------- procedural families
@pytest.mark.parametrize("family", NEW_FAMILIES)
@pytest.mark.parametrize("shape", [(64, 64), (32, 32), (192, 32)])
def test_new_family_is_seeded_fills_the_slot_and_uses_both_colours(family, shape):
    def draw(seed):
        return make_texture(family, *shape, RED, BLUE, np.random.default_rng(seed))

    first = draw(0)
    assert first.shape == (*shape, 3) and first.dtype == np.uint8
    np.testing.assert_array_equal(first, draw(0))
    assert not np.array_equal(first, draw(1))
    for seed in range(5):
        t = draw(seed)[..., 2] / 255.0  # 0: the first colour, 1: the second
        assert (t < 0.5).any() and (t > 0.5).any(), seed
        np.testing.assert_allclose(draw(seed)[..., 0] / 255.0, 1.0 - t, atol=1.5 / 255)  # a blend of the two only


def test_every_procedural_family_has_a_name_and_bad_names_are_refused():
    assert set(NEW_FAMILIES) <= set(PROCEDURAL_FAMILIES)
    with pytest.raises(ValueError, match=r"unknown texture family 'plaid'; valid: \['solid'"):
        make_texture("plaid", 8, 8, RED, BLUE, np.random.default_rng(0))
    with pytest.raises(ValueError, match="family 'photo' needs photos"):
        make_texture("photo", 8, 8, RED, BLUE, np.random.default_rng(0))


# ---------------------------------------------------------------------- photographs
def test_shipped_photos_load_and_are_licensed():
    assert shipped_photos() == PHOTOS
    licences = (PHOTO_DIR / "LICENSES.md").read_text()
    for name, img in zip(PHOTOS, load_shipped_photos(PHOTOS)):
        assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3 and min(img.shape[:2]) == 160, name
        assert f"`{name}.jpg`" in licences, name
    assert sum(p.stat().st_size for p in PHOTO_DIR.iterdir()) < 600_000
    assert load_shipped_photos(["brick"])[0] is load_shipped_photos(["brick"])[0]  # read once per process


@pytest.mark.parametrize("shape", [(64, 64), (192, 32)])
def test_photo_texture_crops_the_photos(shape):
    ramp = np.repeat(np.linspace(0, 255, 160).astype(np.uint8)[None, :, None], 120, axis=0).repeat(3, axis=2)
    green = np.zeros((50, 70, 3), np.uint8)
    green[..., 1] = 200
    bank = (ramp, green)
    tex = photo_texture(bank, *shape, np.random.default_rng(3))
    assert tex.shape == (*shape, 3) and tex.dtype == np.uint8
    np.testing.assert_array_equal(tex, photo_texture(bank, *shape, np.random.default_rng(3)))
    assert len({photo_texture(bank, *shape, np.random.default_rng(seed)).tobytes() for seed in range(12)}) > 3
    faces = tex.reshape(-1, shape[1], shape[1], 3) if shape[0] > shape[1] else tex[None]
    for face in faces:  # each crop is either grey (from the ramp) or the green photo
        grey = np.all(face[..., :1] == face, axis=-1).all()
        assert grey or np.all(face == green[0, 0]), face[0, 0]


def test_a_folder_of_user_photos_works_end_to_end(tmp_path):
    folder = tmp_path / "bench"
    folder.mkdir()
    colours = {"a.png": (20, 200, 40), "b.png": (220, 30, 200)}
    for name, colour in colours.items():
        write_png(folder / name, colour)
    (folder / "notes.txt").write_text("not an image")  # ignored
    spec = {"groups": {"texture": photo_entry(photo_dir=str(folder))}}
    env = robo_asym.make("push", randomization=spec, image_size=48)
    ref = robo_asym.make("push", randomization="none", image_size=48)
    obs, info = env.reset(seed=0)
    assert info["domain"]["texture/table/family"] == "photo"
    textures = env.modder.groups["texture"]
    t = textures.texture_ids["table"]
    pixels = {tuple(p) for p in env.model.tex_data[textures.slices[t]].reshape(-1, 3)}
    assert pixels and pixels <= set(colours.values())  # the table shows the user's photos, nothing else
    assert np.abs(obs["image"].astype(int) - ref.reset(seed=0)[0]["image"]).mean() > 1.0
    env.close()
    ref.close()


def test_relative_photo_dir_resolves_against_the_splits_file(tmp_path, monkeypatch, fresh_registry):
    config = tmp_path / "config"
    (config / "photos").mkdir(parents=True)
    write_png(config / "photos" / "one.png", (10, 20, 30))
    path = config / "mine.json"
    path.write_text(json.dumps({"bench": {"groups": {"texture": photo_entry(photo_dir="photos")}}}))
    monkeypatch.chdir(tmp_path)  # not the file's folder
    load_splits(path)
    assert texture("bench")["photo_dir"] == str((config / "photos").resolve())
    assert load_photo_dir(config / "photos") is load_photo_dir(str(config / "photos"))  # cached by path


@pytest.mark.parametrize(("case", "message"), [
    ("empty", "split 'bad', texture.photo_dir: photo folder {dir} holds no images"),
    ("missing", "split 'bad', texture.photo_dir: photo folder {dir} does not exist"),
    ("garbage", "split 'bad', texture.photo_dir: cannot read image file {dir}/broken.png"),
    ("unknown", "split 'bad', texture.photos: unknown photo ['plaid']; valid: ['astronaut', 'brick', "),
    ("no photos", "split 'bad', texture.families: family 'photo' needs 'photos' (shipped: ['astronaut', "),
    ("not photo", "split 'bad', texture.photos: given, but 'photo' is not among the families ['solid']"),
])
def test_photo_errors_name_the_problem_and_the_choices(tmp_path, case, message, fresh_registry):
    folder = tmp_path / "imgs"
    if case != "missing":
        folder.mkdir()
    if case == "garbage":
        write_png(folder / "fine.png", (1, 2, 3))
        (folder / "broken.png").write_bytes(b"\x89PNG not really" * 10)
    entry = {
        "unknown": photo_entry(photos=["brick", "plaid"]),
        "no photos": photo_entry(),
        "not photo": {**photo_entry(photos=["brick"]), "families": ["solid"]},
    }.get(case, photo_entry(photo_dir=str(folder)))
    want = re.escape(message.format(dir=folder.resolve()))
    with pytest.raises(ValueError, match=want):
        register_split("bad", {"groups": {"texture": entry}})
    with pytest.raises(ValueError, match=want):  # the env refuses it before building anything
        robo_asym.make("push", randomization={"name": "bad", "groups": {"texture": entry}})
    assert "bad" not in available_splits()


# ---------------------------------------------------------------------- the registry
def test_a_user_file_loaded_first_keeps_the_shipped_splits(tmp_path, fresh_registry):
    path = tmp_path / "mine.json"
    path.write_text(json.dumps({"_doc": "mine", "mine": {"groups": {"camera": dict(
        position=[0.1, 0.1], rotation_deg=[0, 0], fovy_deg=[0, 0])}}}))
    assert set(load_splits(path)) == {"mine"}
    assert get_split("heldout").groups == get_split("heldout").groups and "heldout" in available_splits()
    assert set(shipped_splits()) <= set(available_splits()) and "mine" in available_splits()
    assert get_split("mine").source == str(path)
    load_splits(path)  # the same file again: fine
    load_splits(splits.SPLITS_FILE)  # the shipped file again: fine


def test_clashing_names_are_refused_and_nothing_is_added(tmp_path, fresh_registry):
    camera = {"camera": {"position": [0.1, 0.1], "rotation_deg": [0, 0], "fovy_deg": [0, 0]}}
    other = {"camera": {"position": [0.2, 0.2], "rotation_deg": [0, 0], "fovy_deg": [0, 0]}}
    register_split("mine", {"groups": camera})
    register_split("mine", {"groups": camera})  # the same spec again: fine
    with pytest.raises(ValueError, match=r"split 'mine' is already registered \(from register_split\)"):
        register_split("mine", {"groups": other})
    path = tmp_path / "clash.json"
    path.write_text(json.dumps({"fresh": {"groups": camera}, "mine": {"groups": other}}))
    with pytest.raises(ValueError, match="split 'mine' is already registered .* unregister_split"):
        load_splits(path)
    assert "fresh" not in available_splits()  # all or nothing
    path.write_text(json.dumps({"train": {"groups": camera}}))
    with pytest.raises(ValueError, match="split 'train' is a shipped split .* cannot be redefined"):
        load_splits(path)
    assert get_split("train").groups["camera"]["position"] == [0.0, 0.06]


def test_unregister_split(fresh_registry):
    register_split("mine", {"groups": {}})
    unregister_split("mine")
    assert "mine" not in available_splits()
    register_split("mine", {"groups": {"camera": {"position": [0, 1], "rotation_deg": [0, 0], "fovy_deg": [0, 0]}}})
    with pytest.raises(ValueError, match="'heldout' is a shipped split and cannot be removed"):
        unregister_split("heldout")
    with pytest.raises(ValueError, match=r"unknown randomisation split 'nope'; valid: \["):
        unregister_split("nope")


def test_unreadable_or_invalid_files_are_named(tmp_path, fresh_registry):
    missing = tmp_path / "missing.json"
    with pytest.raises(ValueError, match=re.escape(f"cannot read splits file {missing}")):
        load_splits(missing)
    broken = tmp_path / "broken.json"
    broken.write_text("{not json")
    with pytest.raises(ValueError, match=re.escape(f"cannot read splits file {broken}")):
        load_splits(broken)
    broken.write_text("[1, 2]")
    with pytest.raises(ValueError, match=re.escape(f"splits file {broken}: expected a JSON object")):
        load_splits(broken)
    bad = {"bad": {"groups": {"camera": {"position": [0.2, 0.1], "rotation_deg": [0, 1], "fovy_deg": [0, 1]}}}}
    broken.write_text(json.dumps(bad))
    with pytest.raises(ValueError, match=re.escape(f"splits file {broken}: split 'bad', camera.position: need finite")):
        load_splits(broken)
    bad = {"bad": {"groups": {"texture": {**photo_entry(photos=["brick"]), "families": ["photo", "plaid"]}}}}
    broken.write_text(json.dumps(bad))
    with pytest.raises(ValueError, match=re.escape("split 'bad', texture.families: unknown texture family ['plaid']; "
                                                   "valid: ['solid', 'checker'")):
        load_splits(broken)
    assert "bad" not in available_splits()


# ---------------------------------------------------------------------- the diagnostic split files under eval/
EVAL_DIR = splits.SPLITS_FILE.parents[2] / "eval"
DYNAMICS = ("object_mass", "friction", "damping", "action_gain")


@pytest.mark.parametrize("name", ["probe_splits.json", "distractor_splits.json", "dynamics_splits.json"])
def test_the_eval_split_files_load_next_to_the_shipped_ones(name, fresh_registry):
    added = load_splits(EVAL_DIR / name)
    assert added and not set(added) & set(shipped_splits())
    assert get_split("heldout").groups["camera"]["position"] == [0.06, 0.09]


def test_dynamics_splits_change_only_dynamics_and_train_stays_short_of_heldout(fresh_registry):
    load_splits(EVAL_DIR / "dynamics_splits.json")
    train, val, held = (get_split(s).groups for s in ("train", "val", "heldout"))
    for name in ("val-latency50", "val-dynedge"):  # val's looks and distractors; only the dynamics differ
        groups = get_split(name).groups
        assert {g: e for g, e in groups.items() if g != "dynamics"} == \
            {g: e for g, e in val.items() if g != "dynamics"}, name
    edge, late = get_split("val-dynedge").groups["dynamics"], get_split("val-latency50").groups["dynamics"]
    for p in DYNAMICS:  # the upper half of train's magnitudes: train's edge, never heldout's range
        assert train["dynamics"][p][0] < edge[p][0] <= edge[p][1] == train["dynamics"][p][1] <= held["dynamics"][p][0]
    assert edge["latency_prob"] == val["dynamics"]["latency_prob"]
    assert [late[p] for p in DYNAMICS] == [val["dynamics"][p] for p in DYNAMICS]
    assert train["dynamics"]["latency_prob"][1] < late["latency_prob"][0] < held["dynamics"]["latency_prob"][0]
    wide = get_split("train-latency80").groups  # a training variant: train, with latency more often
    assert {g: e for g, e in wide.items() if g != "dynamics"} == {g: e for g, e in train.items() if g != "dynamics"}
    assert [wide["dynamics"][p] for p in DYNAMICS] == [train["dynamics"][p] for p in DYNAMICS]
    assert wide["dynamics"]["latency_prob"][1] < held["dynamics"]["latency_prob"][0]
