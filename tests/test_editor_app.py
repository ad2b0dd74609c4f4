"""The editor's panel logic on a real viser server (no browser): the status line, what a redraw
sends, and the colours of the drawn meshes."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from shapehandles.editor import jobs
from shapehandles.editor.app import start_editor
from shapehandles.handle_file import HandleSet, save_handles
from shapehandles.viz.colors import handle_colors


def _boxes(n: int) -> HandleSet:
    rng = np.random.default_rng(0)
    return HandleSet("cuboid", np.concatenate([rng.uniform(-0.8, 0.8, (n, 3)), rng.uniform(0.01, 0.05, (n, 3)),
                                               np.tile([1.0, 0, 0, 0, 1, 0], (n, 1))], 1))


@pytest.fixture
def editor(tmp_path):
    ed = start_editor(save_handles(_boxes(3), tmp_path / "in.json"), tmp_path / "out.json", port=0)
    yield ed
    ed.close()


def _wait(cond, what: str, timeout: float = 10.0) -> None:
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.01)


def test_undo_updates_the_status_line(editor):
    """After Undo the status still said "Saved" (or the last model result) (issue #18)."""
    editor.state.set_half_extents(0, [0.1, 0.1, 0.1])
    editor.state.end_gesture()
    editor.state.set_half_extents(1, [0.2, 0.2, 0.2])
    editor.save()
    assert editor.status == "Saved `out.json`."
    editor.undo()
    assert editor.status == "Undone: back to before the last step (1 more to undo)."
    editor.undo()
    assert editor.status == "Undone: back to the start."
    editor.undo()
    assert editor.status == "Nothing to undo."
    editor.remove(2)
    assert editor.status.startswith("Removed handle 2.")


def test_a_busy_message_stays_until_the_job_ends(editor):
    """The "busy" line was overwritten at once; it now stays on top until the job shows its result."""
    release = threading.Event()

    def job() -> None:
        release.wait(10)
        editor._jobs.finish("Done: the result.")

    assert editor._jobs.submit(job, "Working on it...")
    assert editor.status == "Working on it..."
    editor.save()  # something else happens meanwhile: shown below, the busy line stays
    assert editor.status == "Working on it...  \nSaved `out.json`."
    assert not editor._jobs.submit(job, "Another job...")  # refused while one runs, and said so below
    assert editor.status == f"Working on it...  \n{jobs.BUSY}"
    release.set()
    _wait(lambda: editor.status == "Done: the result.", "the job's result")
    assert editor._jobs.submit(lambda: editor._jobs.finish("again"), "Second job...")  # free again
    _wait(lambda: editor.status == "again", "the second job")


def test_a_failing_job_shows_its_error_and_frees_the_worker(editor):
    def job() -> None:
        raise ValueError("boom")

    assert editor._jobs.submit(job, "Working...")
    _wait(lambda: editor.status == "**error:** ValueError: boom", "the error")
    assert editor._jobs.submit(lambda: editor._jobs.finish("ok"), "Working...")
    _wait(lambda: editor.status == "ok", "the next job")


def test_redraw_sends_only_what_changed_and_meshes_take_the_slot_colours(tmp_path):
    """10,000 handles took ~150 s to open, and every click redrew them all (issue #18)."""
    ed = start_editor(save_handles(_boxes(600), tmp_path / "in.json"), tmp_path / "out.json", port=0)
    try:
        meshes = dict(ed._meshes)
        assert len(meshes) == 600
        ed._select(5)
        ed.state.set_half_extents(7, [0.1, 0.1, 0.1])
        ed.redraw()
        again = ed._meshes
        assert [i for i in meshes if again[i] is not meshes[i]] == [7]  # only the edited handle was re-sent
        ed.state.replace(HandleSet("cuboid", ed.state.handles.params[::-1].copy()))  # the same handles, reversed
        ed.redraw()
        palette = handle_colors(600)
        assert tuple(ed._meshes[599].color) == tuple(palette[0, :3])  # handle 0, now in slot 599, keeps its colour
        assert all(tuple(ed._meshes[i].color) == tuple(palette[ed.state.colors[i], :3]) for i in range(600))
    finally:
        ed.close()


def test_drawing_many_handles_shows_progress_on_stderr(tmp_path, capsys):
    import viser

    from shapehandles.editor.app import Editor
    from shapehandles.editor.state import EditorState

    server = viser.ViserServer(port=0, verbose=False)
    ed = Editor(EditorState(_boxes(600), tmp_path / "out.json"), server, progress=True)
    try:
        assert "drawing handles" in capsys.readouterr().err
        ed.redraw()  # nothing changed: nothing drawn, no bar
        assert capsys.readouterr().err == ""
    finally:
        ed.close()
