"""Headless rendering: size, non-blank, a box lands where the camera says, views, CLI."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from shapehandles.errors import ShapeHandlesError
from shapehandles.handle_file import HandleSet, save_handles
from shapehandles.viz.render import (
    BACKGROUND,
    Scene,
    camera_matrices,
    load_source,
    parse_view,
    render_handles,
    render_mesh,
    render_points,
    render_scene,
    save_png,
)

WHITE = np.array(BACKGROUND) * 255


def box(center=(0, 0, 0), half=(0.2, 0.2, 0.2)) -> np.ndarray:
    return np.array([*center, *half, 1, 0, 0, 0, 1, 0], dtype=float)


def foreground(image: np.ndarray) -> np.ndarray:
    """Mask of pixels that are not background."""
    return np.abs(image.astype(float) - WHITE).max(axis=2) > 8


def test_empty_scene_is_background_and_a_box_is_not():
    empty = render_scene(Scene(), (64, 48), "iso")
    assert empty.shape == (48, 64, 3) and empty.dtype == np.uint8
    assert not foreground(empty).any()
    img = render_handles(HandleSet("cuboid", box()[None]), (64, 48), "iso")
    assert img.shape == (48, 64, 3)
    assert 0.02 < foreground(img).mean() < 0.6
    assert img.std() > empty.std() + 5


@pytest.mark.parametrize("size", [(120, 80), (80, 120), (33, 17)])
def test_requested_size(size):
    img = render_handles(HandleSet("cuboid", box()[None]), size, "front")
    assert img.shape == (size[1], size[0], 3)


def project(point, view, size):
    mvp, _, _ = camera_matrices(parse_view(view), size)
    clip = mvp @ np.array([*point, 1.0])
    ndc = clip[:3] / clip[3]
    w, h = size
    return (ndc[0] + 1) / 2 * w, (1 - ndc[1]) / 2 * h  # image x right, y down


@pytest.mark.parametrize(
    "center,view,expect",
    [
        ((0.6, 0, 0), "front", "right"),  # +X is to the right when looking from +Z
        ((0, 0.6, 0), "front", "up"),  # +Y up
        ((0, 0, 0.6), "side", "left"),  # looking from +X, +Z is to the left
        ((0, 0, 0.6), "top", "down"),  # from above, the front (+Z) is at the bottom
    ],
)
def test_cuboid_renders_where_expected(center, view, expect):
    size = (96, 96)
    img = render_handles(HandleSet("cuboid", box(center, (0.12, 0.12, 0.12))[None]), size, view)
    ys, xs = np.nonzero(foreground(img))
    cx, cy = xs.mean(), ys.mean()
    px, py = project(center, view, size)
    assert abs(cx - px) < 3 and abs(cy - py) < 3
    offset = {"right": cx - 48, "left": 48 - cx, "up": 48 - cy, "down": cy - 48}[expect]
    assert offset > 15


def test_nearer_box_hides_the_farther_one():
    red, blue = (1.0, 0.0, 0.0), (0.0, 0.0, 1.0)
    near = HandleSet("cuboid", box((0, 0, 0.5), (0.2, 0.2, 0.05))[None])
    far = HandleSet("cuboid", box((0, 0, -0.5), (0.4, 0.4, 0.05))[None])
    scene = Scene().add_handles(far, colors=[blue]).add_handles(near, colors=[red])
    img = render_scene(scene, (64, 64), "front").astype(int)
    centre = img[32, 32]
    assert centre[0] > centre[2] + 40  # red in front
    red_edge, _ = project((0.2, 0, 0.5), "front", (64, 64))
    blue_edge, _ = project((0.4, 0, -0.5), "front", (64, 64))
    assert blue_edge > red_edge + 2
    corner = img[32, round((red_edge + blue_edge) / 2)]  # beyond the red box, inside the blue one
    assert corner[2] > corner[0] + 40


def test_highlight_is_yellow():
    hs = HandleSet("cuboid", box()[None])
    img = render_handles(hs, (64, 64), "front", highlight=[0]).astype(int)
    r, g, b = img[32, 32]
    assert r > 150 and g > 120 and b < 80


def test_sphere_triangle_mesh_and_points_render():
    st = HandleSet("sphere_triangle", np.array([[0.1, 0.1, 0.1, -0.5, 0, 0, 0.5, 0, 0, 0, 0.5, 0]]))
    assert foreground(render_handles(st, (64, 64))).mean() > 0.05
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float) - 0.3
    assert foreground(render_mesh(v, np.array([[0, 1, 2]]), (64, 64), "front")).mean() > 0.05
    pts = np.random.default_rng(0).normal(size=(200, 3)) * 0.3
    assert foreground(render_points(pts, (64, 64))).mean() > 0.02


def test_nonexisting_handles_are_not_drawn():
    hs = HandleSet("cuboid", box()[None], existence=np.array([0.2]))
    assert not foreground(render_handles(hs, (32, 32))).any()


def test_bad_inputs_raise_clear_errors(tmp_path):
    with pytest.raises(ShapeHandlesError, match="unknown view"):
        parse_view("diagonal")
    with pytest.raises(ShapeHandlesError, match="elevation"):
        parse_view("10,120")
    with pytest.raises(ShapeHandlesError, match="out of range"):
        render_scene(Scene(), (0, 10))
    with pytest.raises(ShapeHandlesError, match="NaN"):
        Scene().add_points(np.array([[np.nan, 0, 0]]))
    with pytest.raises(ShapeHandlesError, match=".png"):
        save_png(np.zeros((4, 4, 3), np.uint8), tmp_path / "x.jpg")
    with pytest.raises(ShapeHandlesError, match="not found"):
        load_source(tmp_path / "missing.npy")
    np.save(tmp_path / "bad.npy", np.zeros((5, 2)))
    with pytest.raises(ShapeHandlesError, match="at least 3 columns"):
        load_source(tmp_path / "bad.npy")


def test_save_png_round_trip(tmp_path):
    from PIL import Image

    img = render_handles(HandleSet("cuboid", box()[None]), (40, 30))
    out = save_png(img, tmp_path / "a.png")
    back = np.asarray(Image.open(out))
    assert np.array_equal(back, img)
    assert [p.name for p in tmp_path.iterdir()] == ["a.png"]  # no temporary left behind


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "shapehandles.cli.main", "render", *map(str, args)], capture_output=True, text=True)


def test_cli_render_with_point_cloud(tmp_path):
    from PIL import Image

    hf = save_handles(HandleSet("cuboid", np.stack([box((0, -0.3, 0)), box((0, 0.3, 0), (0.1, 0.1, 0.1))])), tmp_path / "h.json")
    np.save(tmp_path / "p.npy", np.random.default_rng(1).normal(size=(300, 3)) * 4 + 7)  # any frame
    r = run_cli(hf, tmp_path / "p.npy", "-o", tmp_path / "o.png", "--size", "160", "80", "--view", "30,20")
    assert r.returncode == 0, r.stderr
    im = np.asarray(Image.open(tmp_path / "o.png"))
    assert im.shape == (80, 160, 3)
    assert foreground(im[:, :80]).mean() > 0.05 and foreground(im[:, 80:]).mean() > 0.05


def test_cli_errors_are_one_line(tmp_path):
    r = run_cli(tmp_path / "missing.json", "-o", tmp_path / "o.png")
    assert r.returncode == 2 and "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
    hf = save_handles(HandleSet("cuboid", box()[None]), tmp_path / "h.json")
    r = run_cli(hf, "-o", tmp_path / "o.png", "--view", "nowhere")
    assert r.returncode == 2 and "unknown view" in r.stderr and not (tmp_path / "o.png").exists()
