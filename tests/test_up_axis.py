"""The input's up axis (``--up``) and the handle file's frame rotation.

A chair of boxes is written Y-up and turned to each of the six up axes (exact signed axis
permutations, written with full precision). Its parts have distinct sizes and principal axes, so
their PCA cuboids are well defined (a round leg's are not: any axis across it is principal, and
rounding decides which) and come out in a fixed order (by volume). Loaded with the matching ``--up``, every turned copy
gives the Y-up original's canonical mesh and handles, and the frame maps them back onto the
turned input; bad rotations in a file fail with one line; training augmentation is seeded and
changes batches only when switched on.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from _train_fixtures import TINY, make_dataset
from conftest import assert_clean_failure, run_cli

from shapehandles.cli.main import main as cli_main
from shapehandles.data.meshes import load_mesh, read_mesh, up_rotation
from shapehandles.errors import ShapeHandlesError
from shapehandles.eval.shapes import in_frame_of
from shapehandles.handle_file import Frame, HandleSet, load_handles, parse_handles, save_handles
from shapehandles.handles import get_handle_type
from shapehandles.up_axis import UP_AXES

REL = 1e-9


def write_obj(path: Path, v: np.ndarray, f: np.ndarray) -> Path:
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in v.tolist()] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in f.tolist()]
    path.write_text("\n".join(lines) + "\n")
    return path


# (centre, full extents, angle about +Y in degrees) of each part: a seat, a back, four legs
PARTS = [((0.0, 0.5, 0.0), (0.9, 0.08, 0.7), 8), ((0.0, 1.0, -0.33), (0.85, 0.7, 0.06), 5),
         ((-0.38, 0.23, 0.3), (0.07, 0.46, 0.1), 3), ((0.38, 0.23, 0.3), (0.08, 0.45, 0.11), -4),
         ((-0.38, 0.23, -0.3), (0.09, 0.47, 0.06), 12), ((0.38, 0.23, -0.3), (0.06, 0.44, 0.12), -9)]


def box_chair() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertices, faces and per-face part labels of a chair made of boxes (:data:`PARTS`)."""
    import trimesh

    vs, fs, labels, off = [], [], [], 0
    for k, (c, e, deg) in enumerate(PARTS):
        t = trimesh.transformations.rotation_matrix(np.radians(deg), [0, 1, 0])
        t[:3, 3] = c
        m = trimesh.creation.box(extents=e, transform=t)
        vs.append(m.vertices)
        fs.append(m.faces + off)
        labels += [k] * len(m.faces)
        off += len(m.vertices)
    return np.concatenate(vs), np.concatenate(fs), np.array(labels)


@pytest.fixture(scope="module")
def chairs(tmp_path_factory) -> dict[str, Path]:
    """``chairs[up]``: the chair as an OBJ whose up axis is ``up`` (``y``: the original), with a ``.seg``."""
    d = tmp_path_factory.mktemp("up")
    v0, f, labels = box_chair()
    out = {}
    for up in UP_AXES:
        sub = d / up
        sub.mkdir()
        out[up] = write_obj(sub / "chair.obj", v0 @ up_rotation(up), f)  # rows: Q^T x, so Q turns it back
        (sub / "chair.seg").write_text("\n".join(map(str, labels.tolist())) + "\n")
    return out


def run_inproc(capsys, *argv) -> tuple[int, str, str]:
    """Run ``shapehandles ARGV`` in this process; return (exit code, stdout, stderr)."""
    try:
        cli_main([str(a) for a in argv])
        code = 0
    except SystemExit as e:
        code = e.code or 0
    out = capsys.readouterr()
    return code, out.out, out.err


def cli_ok(capsys, *argv) -> str:
    """Run a command that must succeed; its stdout."""
    code, out, err = run_inproc(capsys, *argv)
    assert code == 0, err
    return out


def close(a, b, rel=REL):
    np.testing.assert_allclose(a, b, rtol=0, atol=rel * max(1.0, float(np.abs(b).max())))


def same_points(a: np.ndarray, b: np.ndarray, rel=REL) -> None:
    """The two point sets coincide (any order): every point has a partner within ``rel``."""
    from scipy.spatial import cKDTree

    tol = rel * max(1.0, float(np.abs(b).max()))
    assert len(a) == len(b)
    assert cKDTree(b).query(a)[0].max() <= tol and cKDTree(a).query(b)[0].max() <= tol


def same_shape(a: HandleSet, b: HandleSet, rel=REL) -> None:
    """The handle unions agree (in any order and parametrisation): the union's signed distance at probes."""
    ht = a.handle_type
    probes = torch.as_tensor(np.random.default_rng(5).uniform(-1.1, 1.1, (3000, 3)))

    def union(h):
        return ht.signed_distance(probes[None], torch.as_tensor(h.existing().params)[:, None]).min(0).values

    assert a.num_existing == b.num_existing
    torch.testing.assert_close(union(a), union(b), atol=rel, rtol=0)


def test_rotations_are_proper_and_turn_the_axis_up():
    for up in UP_AXES:
        q = up_rotation(up)
        axis = np.zeros(3)
        axis["xyz".index(up[-1])] = -1.0 if up.startswith("-") else 1.0
        assert np.linalg.det(q) == 1.0 and np.array_equal(q @ q.T, np.eye(3))
        assert np.array_equal(q @ axis, [0.0, 1.0, 0.0])
    assert np.array_equal(up_rotation("z") @ [1.0, 2.0, 3.0], [1.0, 3.0, -2.0])  # (x, y, z) -> (x, z, -y)


@pytest.mark.parametrize("up", UP_AXES)
def test_load_mesh_turns_each_axis_up(chairs, up):
    y, m = load_mesh(chairs["y"]), load_mesh(chairs[up], up)
    close(m.vertices, y.vertices)
    raw, _ = read_mesh(chairs[up])
    close(m.frame.to_source(m.vertices), raw)
    close(m.frame.to_canonical(raw), m.vertices)


@pytest.mark.parametrize("up", UP_AXES)
def test_fit_cuboids_up_round_trip(chairs, up, capsys, tmp_path):
    """Canonical cuboids equal the Y-up original's; exported in the source frame they overlay the turned input."""
    paths = {}
    for name, up_flag in (("base", "y"), ("turned", up)):
        src = chairs[up_flag]
        paths[name] = tmp_path / f"{name}.json"
        cli_ok(capsys, "fit-cuboids", src, "--segmentation", src.with_suffix(".seg"), "-o", paths[name], f"--up={up_flag}")
        cli_ok(capsys, "export", paths[name], "-o", tmp_path / f"{name}.obj")
    base, turned = load_handles(paths["base"]), load_handles(paths["turned"])
    same_shape(turned, base)
    assert ("rotation" in json.loads(paths["turned"].read_text())["frame"]) == (up != "y")
    # the turned export (source frame) is the original's export turned as the input was
    same_points(read_mesh(tmp_path / "turned.obj")[0], read_mesh(tmp_path / "base.obj")[0] @ up_rotation(up))


def test_spheremesh_and_prepare_with_up_z(chairs, capsys, tmp_path):
    for up in ("y", "z"):
        cli_ok(capsys, "spheremesh", chairs[up], "-o", tmp_path / f"s_{up}.json", "--up", up, "--min-spheres", "8",
               "--max-spheres", "12", "--samples", "2000")
        cli_ok(capsys, "prepare", "folder", "--root", chairs[up].parent, "-o", tmp_path / f"d_{up}", "--up", up,
               "--points", "256", "--quiet")
    s_y, s_z = load_handles(tmp_path / "s_y.json"), load_handles(tmp_path / "s_z.json")
    same_shape(s_z, s_y, 1e-7)
    centres = lambda h: h.frame.to_source(h.params[:, 3:].reshape(-1, 3))  # noqa: E731 - the spheres' centres
    same_points(centres(s_z), centres(s_y) @ up_rotation("z"), 1e-7)
    r_y, r_z = (load_handles(tmp_path / f"d_{u}" / "shapes" / "chair.json") for u in ("y", "z"))
    same_shape(r_z, r_y)
    same_points(r_z.frame.to_source(r_z.params[:, :3]), r_y.frame.to_source(r_y.params[:, :3]) @ up_rotation("z"))
    p_y, p_z = (np.load(tmp_path / f"d_{u}" / "shapes" / "chair.points.npy") for u in ("y", "z"))
    close(p_z, p_y, 1e-6)
    settings = json.loads((tmp_path / "d_z" / "settings.json").read_text())
    assert settings["up"] == "z"
    code, _, err = run_inproc(capsys, "prepare", "folder", "--root", chairs["z"].parent, "-o", tmp_path / "d_z", "--points", "256",
                           "--quiet")
    assert code == 2 and "up='z'" in err  # resuming with another up axis is refused


def test_prepare_resumes_a_folder_made_before_up(chairs, capsys, tmp_path):
    out = tmp_path / "d"
    cli_ok(capsys, "prepare", "folder", "--root", chairs["y"].parent, "-o", out, "--points", "64", "--quiet")
    f = out / "settings.json"
    old = json.loads(f.read_text())
    del old["up"]
    f.write_text(json.dumps(old))
    cli_ok(capsys, "prepare", "folder", "--root", chairs["y"].parent, "-o", out, "--points", "64", "--quiet")


def test_parse_with_up_maps_back_to_the_input(chairs, capsys, tmp_path):
    from shapehandles.train import preset, run

    tiny = {**TINY, "iterations": 3, "checkpoint_every": 3}
    ckpt = run(preset("cuboid-parse", data=make_dataset(tmp_path / "data"), out=tmp_path / "run", **tiny), progress=False)
    for up in ("y", "-x"):
        cli_ok(capsys, "parse", chairs[up], "--checkpoint", ckpt, "-o", tmp_path / f"p{up}.json", f"--up={up}")
    a, b = load_handles(tmp_path / "py.json"), load_handles(tmp_path / "p-x.json")
    close(b.params, a.params, 1e-4)  # the same network on the same (turned back) points
    close(b.frame.to_source(b.params[:, :3]), a.frame.to_source(a.params[:, :3]) @ up_rotation("-x"), 1e-4)


def test_iou_and_evaluate_across_rotated_frames(chairs, capsys, tmp_path):
    """A prediction in a rotated frame scores against a ground truth in another frame as in its own."""
    seg = chairs["y"].with_suffix(".seg")
    cli_ok(capsys, "fit-cuboids", chairs["y"], "--segmentation", seg, "-o", tmp_path / "y.json")
    cli_ok(capsys, "fit-cuboids", chairs["z"], "--segmentation", seg, "-o", tmp_path / "z.json", "--up", "z")
    scores = {}
    for name, pred, target, up in (("same", "y.json", chairs["y"], "y"), ("up", "z.json", chairs["z"], "z"),
                                   ("reframed", "z.json", chairs["z"], "y")):
        scores[name] = json.loads(cli_ok(capsys, "iou", tmp_path / pred, target, "--up", up))["iou"]
    assert scores["same"] > 0.5
    assert scores["up"] == pytest.approx(scores["same"], abs=1e-6)
    assert scores["reframed"] == pytest.approx(scores["same"], abs=0.03)
    cli_ok(capsys, "evaluate", "--pred", tmp_path / "z.json", "--gt", chairs["z"], "--up", "z", "-o", tmp_path / "r.json", "--quiet")
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["rows"][0]["iou"] == pytest.approx(scores["same"], abs=1e-6)
    assert report["up"] == "z"  # the report says which up axis its scores used


@pytest.mark.parametrize("type_name", ["cuboid", "sphere_triangle", "superquadric"])
def test_in_frame_of_keeps_every_handle_in_place(type_name):
    """Source-frame occupancy is unchanged by re-framing between two rotated frames."""
    ht = get_handle_type(type_name)
    g = torch.Generator().manual_seed(1)
    params = ht.from_raw(torch.rand(5, ht.num_params, generator=g, dtype=torch.float64) * 2 - 1).numpy()
    pred = HandleSet(type_name, params, frame=Frame(np.array([0.3, -1.0, 2.0]), 2.5, up_rotation("x").T))
    target = Frame(np.array([-0.2, 0.4, 1.0]), 1.5, up_rotation("-z").T)
    moved = in_frame_of(pred, target, "pred")
    src = np.random.default_rng(0).uniform(-3, 3, (4000, 3)) + [0.3, -1.0, 2.0]
    inside_before = ht.inside(torch.as_tensor(pred.frame.to_canonical(src))[None], torch.as_tensor(params)[:, None])
    inside_after = ht.inside(torch.as_tensor(target.to_canonical(src))[None], torch.as_tensor(moved.params)[:, None])
    assert inside_before.any()
    assert (inside_before != inside_after).float().mean() < 1e-3  # only points within rounding of a surface


@pytest.mark.parametrize("type_name", ["cuboid", "sphere_triangle", "superquadric"])
def test_transform_handles_a_mirror(type_name):
    """Under a reflection (det -1) the moved parameters are valid and describe the mirrored handle."""
    ht = get_handle_type(type_name)
    g = torch.Generator().manual_seed(2)
    params = ht.from_raw(torch.rand(6, ht.num_params, generator=g, dtype=torch.float64) * 2 - 1)
    m = torch.diag(torch.tensor([-1.0, 1.0, 1.0], dtype=torch.float64)) @ torch.as_tensor(up_rotation("z"))
    moved = ht.transform(params, m, 1.0, torch.zeros(3, dtype=torch.float64))
    assert ht.validate(moved.numpy()) is None
    points = torch.rand(400, 3, generator=g, dtype=torch.float64) * 2 - 1
    before = ht.signed_distance(points[None], params[:, None])
    after = ht.signed_distance((points @ m.T)[None], moved[:, None])
    torch.testing.assert_close(after, before, atol=1e-9, rtol=0)


BOX = [0.1, 0.2, 0.0, 0.5, 0.25, 0.1, 1, 0, 0, 0, 1, 0]


def test_files_without_rotation_are_unchanged(tmp_path):
    text = json.dumps({"format": "shapehandles/1", "type": "cuboid", "params": [[float(x) for x in BOX]],
                       "frame": {"center": [1.0, -0.0, 2.5], "scale": 3.0}}, indent=1) + "\n"
    (tmp_path / "a.json").write_text(text)
    hs = load_handles(tmp_path / "a.json")
    assert np.array_equal(hs.frame.rotation, np.eye(3))
    save_handles(hs, tmp_path / "b.json")
    assert (tmp_path / "b.json").read_text() == text
    hs.frame = Frame(hs.frame.center, hs.frame.scale, up_rotation("z").T)
    save_handles(hs, tmp_path / "c.json")
    again = load_handles(tmp_path / "c.json")
    assert np.array_equal(again.frame.rotation, up_rotation("z").T)
    close(again.frame.to_source([[0.0, 1.0, 0.0]]), [[1.0, -0.0, 5.5]])  # canonical up is the source's +Z


@pytest.mark.parametrize("rotation, needle", [
    ([[1, 0, 0], [0, 1, 0], [0, 0, 2]], "not orthonormal"),
    ([[-1, 0, 0], [0, 1, 0], [0, 0, 1]], "reflection"),
    ([[1, 0, 0], [0, 1, 0]], "3x3"),
    ([[1, 0, 0], [0, "a", 0], [0, 0, 1]], "3x3"),
    ([[1, 0, 0], [0, float("nan"), 0], [0, 0, 1]], "NaN"),
])
def test_bad_rotation_is_one_clear_error(rotation, needle, tmp_path):
    obj = {"format": "shapehandles/1", "type": "cuboid", "params": [BOX],
           "frame": {"center": [0, 0, 0], "scale": 1.0, "rotation": rotation}}
    with pytest.raises(ShapeHandlesError, match=needle):
        parse_handles(json.loads(json.dumps(obj)), where="f.json")


def test_bad_rotation_and_bad_up_through_the_cli(chairs, tmp_path):
    f = tmp_path / "bad.json"
    f.write_text(json.dumps({"format": "shapehandles/1", "type": "cuboid", "params": [BOX],
                             "frame": {"center": [0, 0, 0], "scale": 1.0, "rotation": [[0, 1, 0], [1, 0, 0], [0, 0, 1]]}}))
    assert_clean_failure(run_cli("export", f, "-o", tmp_path / "x.glb"), "bad.json", "reflection")
    assert not (tmp_path / "x.glb").exists()
    proc = run_cli("spheremesh", chairs["y"], "-o", tmp_path / "s.json", "--up", "w")
    assert proc.returncode == 2 and "--up" in proc.stderr and not (tmp_path / "s.json").exists()


def test_augmentation_changes_batches_only_when_on(tmp_path):
    from shapehandles.data.handle_dataset import HandleDataset
    from shapehandles.train.config import PRESETS, preset
    from shapehandles.train.data import ShapeStream

    assert not any(c.augment_rotate or c.augment_mirror for c in PRESETS.values())
    assert preset("cuboid-parse", augment_mirror=True).augment_mirror
    ds = HandleDataset(make_dataset(tmp_path), "train")
    streams = {k: ShapeStream(ds, 4, 0, 64, rotate=k[0], mirror=k[1]) for k in
               ((False, False), (True, False), (False, True), (True, True))}
    plain = streams[False, False].batch(3)
    again = ShapeStream(ds, 4, 0, 64).batch(3)
    assert torch.equal(plain["points"], again["points"]) and torch.equal(plain["params"], again["params"])
    for key, s in streams.items():
        b = s.batch(3)
        if key == (False, False):
            continue
        assert not torch.allclose(b["points"], plain["points"])
        torch.testing.assert_close(b["points"].norm(dim=-1), plain["points"].norm(dim=-1))
        torch.testing.assert_close(b["points"][..., 1], plain["points"][..., 1])  # about +Y / across x = 0
        assert torch.equal(b["points"], s.batch(3)["points"])  # seeded: the same step, the same batch
        assert get_handle_type("cuboid").validate(b["params"][b["mask"]].double().numpy()) is None
    mirrored, flip = streams[False, True].batch(3)["points"], torch.tensor([-1.0, 1.0, 1.0])
    same = [torch.equal(mirrored[i], plain["points"][i]) for i in range(4)]
    flipped = [torch.equal(mirrored[i], plain["points"][i] * flip) for i in range(4)]
    assert all(a or b for a, b in zip(same, flipped)) and any(flipped) and any(same)


def test_editor_and_info_keep_a_rotated_frame(tmp_path, capsys):
    from shapehandles.editor.state import EditorState

    frame = Frame(np.array([1.0, 2.0, 3.0]), 2.0, up_rotation("-x").T)
    path = save_handles(HandleSet("cuboid", np.array([BOX, BOX]), frame=frame), tmp_path / "a.json")
    s = EditorState(load_handles(path), tmp_path / "edited.json")
    s.set_half_extents(0, [0.2, 0.3, 0.4])
    s.remove(1)
    saved = load_handles(s.save())
    assert np.array_equal(saved.frame.rotation, frame.rotation) and saved.frame.scale == 2.0
    info = json.loads(cli_ok(capsys, "info", path, "--json-output", "--samples", "1000"))
    assert info["frame"]["rotation"] == frame.rotation.tolist()


def test_render_stands_the_source_up_as_its_handles(chairs, capsys, tmp_path):
    """The Z-up chair with its --up z handles draws as the Y-up chair with its own."""
    from PIL import Image

    pictures = []
    for up in ("y", "z"):
        src = chairs[up]
        cli_ok(capsys, "fit-cuboids", src, "--segmentation", src.with_suffix(".seg"), "-o", tmp_path / f"{up}.json", "--up", up)
        cli_ok(capsys, "render", tmp_path / f"{up}.json", src, "-o", tmp_path / f"{up}.png", "--size", "96", "64")
        pictures.append(np.asarray(Image.open(tmp_path / f"{up}.png"), dtype=np.int16))
    assert np.abs(pictures[0] - pictures[1]).max() <= 8


def test_up_auto_is_a_choice_wherever_up_is(chairs):
    """``auto`` passes prepare's check (GRASS, without meshes, still refuses it), and ``load_mesh``
    turns the Z-up box chair up with the estimator's axis, its frame mapping back onto the file."""
    from shapehandles.data.prepare import RecordSettings

    RecordSettings("folder", up="auto").check()
    with pytest.raises(ShapeHandlesError, match="drop --up"):
        RecordSettings("grass", up="auto").check()
    m = load_mesh(chairs["z"], "auto")
    assert np.array_equal(m.frame.rotation, up_rotation("z").T)
    close(m.frame.to_source(m.vertices), read_mesh(chairs["z"])[0])
