"""The editor in a real browser: headless Debian chromium driven by playwright, localhost only.

The server runs in this process (so the test can read the client's camera and aim at the
gizmo); the page edits a handle with a slider and a gizmo drag, saves, undoes, and the saved
files are checked. CI needs ``apt-get install -y --no-install-recommends chromium``.
"""

from __future__ import annotations

import colorsys
import re
import time
from pathlib import Path

import numpy as np
import pytest

from shapehandles.handle_file import HandleSet, load_handles, save_handles
from shapehandles.viz.colors import handle_colors

CHROMIUM = Path("/usr/bin/chromium")
pytestmark = pytest.mark.skipif(
    not CHROMIUM.exists(), reason="needs Debian's chromium at /usr/bin/chromium (apt-get install -y chromium)"
)
sync_api = pytest.importorskip("playwright.sync_api", reason="needs the playwright Python package")

ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run"]
VIEW = {"width": 960, "height": 640}
TIMEOUT_MS = 15_000


def _chair() -> HandleSet:
    rows = [[0, 0, 0, 0.4, 0.05, 0.4], [0, 0.45, -0.35, 0.4, 0.4, 0.05]]
    rows += [[x, -0.45, z, 0.04, 0.4, 0.04] for x in (-0.35, 0.35) for z in (-0.35, 0.35)]
    return HandleSet("cuboid", np.array([r + [1, 0, 0, 0, 1, 0] for r in rows], dtype=float))


def _wait(cond, what: str, timeout: float = 10.0) -> None:
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.05)


@pytest.fixture(scope="module")
def browser():
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), args=ARGS, timeout=TIMEOUT_MS)
        yield b
        b.close()


def _open(browser, editor):
    """A page on the editor that may only talk to the editor's own address."""
    base = f"127.0.0.1:{editor.server.get_port()}"
    blocked: list[str] = []

    def only_local(route) -> None:
        url = route.request.url
        if url.split("//", 1)[-1].startswith(base) or url.startswith(("data:", "blob:")):
            route.continue_()
        else:
            blocked.append(url)
            route.abort()

    page = browser.new_page(viewport=VIEW)
    page.set_default_timeout(TIMEOUT_MS)
    page.route("**/*", only_local)
    page.goto(f"http://{base}", timeout=TIMEOUT_MS)
    page.get_by_role("button", name="Save").wait_for()
    _wait(lambda: any(c.camera.update_timestamp for c in editor.server.get_clients().values()), "the client's camera")
    first = editor.state.existing()[0]
    color = handle_colors(len(editor.state.handles))[first]
    _wait(lambda: _hue_pixels(page.screenshot(), color) > 500, f"handle {first} to render", 20)
    return page, blocked


def _start(tmp_path: Path, handles: HandleSet):
    from shapehandles.editor.app import start_editor

    src = save_handles(handles, tmp_path / "in.json")
    # Plain lighting: software WebGL would spend ~10 s prefiltering the environment map.
    return start_editor(src, tmp_path / "out.json", host="127.0.0.1", port=0, plain_lighting=True)


def _select(page, index: int) -> None:
    page.get_by_label("Handle", exact=True).click()
    page.get_by_role("option", name=str(index), exact=True).click()


def _set_slider(page, label: str, value: float) -> None:
    """Type into the number box beside a slider (the row that holds the label)."""
    row = page.locator("div", has=page.get_by_text(label, exact=True)).filter(has=page.locator("input")).last
    box = row.locator("input:not([type=hidden])").last
    box.fill(str(value))
    box.press("Enter")


def _screen_point(editor, world: np.ndarray, canvas_box: dict) -> tuple[float, float]:
    """Project a world point with the client's camera (OpenCV convention: +z forward, +y down)."""
    from scipy.spatial.transform import Rotation

    cam = next(iter(editor.server.get_clients().values())).camera
    R = Rotation.from_quat(cam.wxyz, scalar_first=True).as_matrix()
    x, y, z = R.T @ (np.asarray(world) - cam.position)
    f = 0.5 * canvas_box["height"] / np.tan(0.5 * cam.fov)
    return canvas_box["x"] + 0.5 * canvas_box["width"] + f * x / z, canvas_box["y"] + 0.5 * canvas_box["height"] + f * y / z


def _hue_pixels(png: bytes, rgb) -> int:
    """How many screenshot pixels have about the hue of ``rgb`` and are clearly coloured."""
    import io

    from PIL import Image

    hsv = np.asarray(Image.open(io.BytesIO(png)).convert("HSV"), dtype=float) / 255.0
    h = colorsys.rgb_to_hsv(*(np.asarray(rgb[:3]) / 255.0))[0]
    dh = np.abs(hsv[..., 0] - h)
    return int(((np.minimum(dh, 1 - dh) < 0.03) & (hsv[..., 1] > 0.3)).sum())


def _shape_rows(page) -> tuple[int, int, int]:
    """``(top, bottom, height)`` of the clearly coloured pixels of the 3D view alone (panels hidden)."""
    import io

    from PIL import Image

    style = page.add_style_tag(content="* { visibility: hidden !important; } canvas { visibility: visible !important; }")
    time.sleep(0.3)
    hsv = np.asarray(Image.open(io.BytesIO(page.screenshot())).convert("HSV"), dtype=float) / 255.0
    style.evaluate("e => e.remove()")
    rows = np.flatnonzero((hsv[..., 1] > 0.3).any(axis=1))
    return int(rows.min()), int(rows.max()), hsv.shape[0]


def test_edit_in_the_browser_then_save_and_undo(browser, tmp_path):
    editor = _start(tmp_path, _chair())
    out = tmp_path / "out.json"
    try:
        page, blocked = _open(browser, editor)
        assert _hue_pixels(page.screenshot(), handle_colors(6)[1]) > 2000  # the back (handle 1) is on screen
        # The camera fits the chair: it filled 40% of the view's height before (issue #18), now about 80%.
        top, bottom, height = _shape_rows(page)
        assert 0 < top and bottom < height - 1, (top, bottom)  # nothing cut off
        assert bottom - top > 0.6 * height, (top, bottom, height)

        _select(page, 1)
        _wait(lambda: editor.state.selected == 1, "the selection to reach the server")
        _set_slider(page, "half-extent y", 0.25)
        _wait(lambda: editor.state.handles.params[1, 4] == 0.25, "the slider edit to reach the server")

        # Drag the gizmo's z arrow (it points left on screen, away from the panel) along itself, towards +z.
        canvas = page.locator("canvas").first.bounding_box()
        centre = editor.state.handles.params[1, 0:3]
        grip = np.array(_screen_point(editor, centre + [0, 0, 0.8 * 0.6], canvas))  # gizmo scale 0.6 for this box
        ahead = np.array(_screen_point(editor, centre + [0, 0, 1.2 * 0.6], canvas)) - grip
        page.mouse.move(*grip)
        time.sleep(0.2)  # let the gizmo see the hover before the press (software WebGL on a busy CPU is slow)
        page.mouse.down()
        for k in range(1, 11):
            page.mouse.move(*(grip + 0.1 * k * ahead))
            time.sleep(0.03)
        page.mouse.up()
        _wait(lambda: editor.state.handles.params[1, 2] > -0.3, "the gizmo drag to move the back along +z")
        shot = page.screenshot(path=str(tmp_path / "editor.png"))

        page.get_by_role("button", name="Save").click()
        _wait(lambda: out.exists(), "Save to write the file")
        saved = load_handles(out)
        moved = saved.params[1]
        assert moved[2] > -0.3 and np.allclose(moved[0:2], [0, 0.45], atol=1e-6), moved
        assert np.allclose(moved[3:6], [0.4, 0.25, 0.05]) and np.allclose(moved[6:12], [1, 0, 0, 0, 1, 0], atol=1e-6)
        assert np.array_equal(saved.params[[0, 2, 3, 4, 5]], _chair().params[[0, 2, 3, 4, 5]])
        page.get_by_text("Saved").wait_for()

        # Undo takes back the drag (one step), not the slider; saving again shows it.
        page.get_by_role("button", name="Undo").click()
        _wait(lambda: editor.state.handles.params[1, 2] == -0.35, "Undo to restore the position")
        page.get_by_text("Undone: back to before the last step (1 more to undo).").wait_for()  # not a stale "Saved"
        stamp = out.stat().st_mtime_ns
        page.get_by_role("button", name="Save").click()
        _wait(lambda: out.stat().st_mtime_ns != stamp, "the second Save")
        again = load_handles(out).params[1]
        assert np.allclose(again[0:6], [0, 0.45, -0.35, 0.4, 0.25, 0.05])
        assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary files left
        assert _hue_pixels(shot, handle_colors(6)[0]) > 500  # the seat is on screen too
        assert blocked == [], f"the page tried to reach beyond localhost: {blocked}"
        page.close()
    finally:
        editor.close()


def test_sphere_triangle_gizmos_and_radius_slider(browser, tmp_path):
    hs = HandleSet("sphere_triangle", np.array([[0.15, 0.1, 0.12, -0.5, 0, 0, 0.5, 0, 0, 0, 0.5, 0.2]]))
    editor = _start(tmp_path, hs)
    try:
        page, blocked = _open(browser, editor)
        _select(page, 0)
        _wait(lambda: len(editor._gizmos) == 3, "one gizmo per sphere")
        assert np.allclose([g.position for g in editor._gizmos], hs.params[0, 3:12].reshape(3, 3))
        _set_slider(page, "radius 2", 0.3)
        _wait(lambda: editor.state.handles.params[0, 1] == 0.3, "the radius edit to reach the server")
        page.get_by_role("button", name="Save").click()
        _wait(lambda: (tmp_path / "out.json").exists(), "Save to write the file")
        assert np.allclose(load_handles(tmp_path / "out.json").params[0], [0.15, 0.3, 0.12, *hs.params[0, 3:]])
        assert blocked == []
        page.close()
    finally:
        editor.close()


def test_superquadric_pose_gizmo_and_exponent_slider(browser, tmp_path):
    hs = HandleSet("superquadric", np.array([[0, 0, 0, 0.4, 0.2, 0.3, 1, 0, 0, 0, 1, 0, 0.5, 1.0]]))
    editor = _start(tmp_path, hs)
    try:
        page, blocked = _open(browser, editor)
        _select(page, 0)
        _wait(lambda: len(editor._gizmos) == 1, "one pose gizmo")
        _set_slider(page, "shape e2 (in xy)", 0.3)
        _wait(lambda: editor.state.handles.params[0, 13] == 0.3, "the exponent edit to reach the server")
        page.get_by_role("button", name="Save").click()
        _wait(lambda: (tmp_path / "out.json").exists(), "Save to write the file")
        assert np.allclose(load_handles(tmp_path / "out.json").params[0], [*hs.params[0, :13], 0.3])
        assert blocked == []
        page.close()
    finally:
        editor.close()


def test_sliders_read_round_numbers_and_clamp_typed_values(browser, tmp_path):
    """Slider labels read "1.984934"; typing 50 made a part 100 units long (issue #18)."""
    hs = _chair()
    hs.params[0, 3] = 0.992467  # a seat half-extent that made the slider's range end 1.984934
    editor = _start(tmp_path, hs)
    try:
        page, blocked = _open(browser, editor)
        _select(page, 0)
        _wait(lambda: editor.state.selected == 0, "the selection to reach the server")
        row = page.locator("div", has=page.get_by_text("half-extent x", exact=True)).filter(has=page.locator("input")).last
        box = row.locator("input:not([type=hidden])").last
        _wait(lambda: box.input_value() == "0.992", "the rounded value in the number box")
        labels = row.inner_text()
        assert "2" in labels.split() and not re.search(r"\d\.\d{4,}", labels), labels
        _set_slider(page, "half-extent x", 50)
        _wait(lambda: editor.state.handles.params[0, 3] == 2.0, "the typed value, clamped to the slider's end")
        _wait(lambda: box.input_value() == "2", "the clamped value shown in the number box")
        page.get_by_role("button", name="Undo").click()
        _wait(lambda: editor.state.handles.params[0, 3] == 0.992467, "Undo")
        assert blocked == []
        page.close()
    finally:
        editor.close()
