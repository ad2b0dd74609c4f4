"""The editor's model actions on a tiny VAE trained by the real loop: Adapt, Sample, Complete.

The editor runs a real viser server (no browser); the actions are the methods its buttons
call, and each result must be exactly what the applications layer gives for the same inputs.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from _train_fixtures import make_dataset, train_tiny_vae
from shapehandles import apps
from shapehandles.editor.actions import ModelActions
from shapehandles.editor.app import start_editor
from shapehandles.errors import ShapeHandlesError
from shapehandles.handle_file import HandleSet, load_handles, save_handles
from shapehandles.threads import torch_threads


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    return make_dataset(tmp_path_factory.mktemp("toy"))


@pytest.fixture(scope="module")
def vae_path(data, tmp_path_factory) -> Path:
    return train_tiny_vae(data, tmp_path_factory.mktemp("vae"), iterations=10)


def test_adapt_sample_complete_match_the_apps_and_undo(vae_path, data, tmp_path):
    """One test, so that the tiny VAE is trained once even when xdist spreads tests over workers."""
    editor = start_editor(data / "shapes" / "toy03.json", tmp_path / "out.json", checkpoint=vae_path, port=0)
    try:
        _adapt_then_undo(editor)
        _sample_then_complete(editor)
    finally:
        editor.close()
    with pytest.raises(ShapeHandlesError, match="generates cuboid handles, the file holds sphere_triangle"):
        ModelActions.load(vae_path, "sphere_triangle")
    st = save_handles(HandleSet("sphere_triangle", np.array([[0.1] * 3 + [0.0] * 9])), tmp_path / "st.json")
    with pytest.raises(ShapeHandlesError, match="sphere_triangle"):
        start_editor(st, tmp_path / "o.json", checkpoint=vae_path, port=0)
    with pytest.raises(ShapeHandlesError, match="checkpoint not found: .*none.safetensors"):
        start_editor(st, tmp_path / "o.json", checkpoint=tmp_path / "none.safetensors", port=0)


def _adapt_then_undo(editor) -> None:
    """Adapt re-fits from the base set; undo gives back the edit and the old base."""
    model, original = editor.actions.model, editor.state.base
    editor.state.set_pose(0, [0.0, 0.8, 0.0], [1, 0, 0, 0])  # lift the shelf's top board
    edited = editor.state.snapshot()
    with torch_threads():
        editor.adapt()
        expected = apps.edit(model, original, edited, gamma=apps.DEFAULT_EDIT_GAMMA)
    assert np.array_equal(editor.state.handles.params, expected.params)
    assert np.array_equal(editor.state.handles.existence, expected.existence)
    assert np.array_equal(editor.state.base.params, expected.params)  # the next adapt starts here
    assert editor.status.startswith("Adapted: coverage")
    assert editor.state.undo() and np.array_equal(editor.state.handles.params, edited.params)
    assert np.array_equal(editor.state.base.params, original.params)


def _sample_then_complete(editor) -> None:
    model = editor.actions.model
    with pytest.raises(ShapeHandlesError, match="select a handle"):
        editor.complete()
    with torch_threads():
        editor.sample()
        assert np.array_equal(editor.state.handles.params, apps.sample(model, 1, seed=1)[0].params)
        editor.state.select(editor.state.existing()[0])
        i = editor.state.selected
        partial = editor.state.snapshot()
        partial = HandleSet(partial.type, partial.params[i : i + 1], partial.existence[i : i + 1])
        editor.complete()
        expected = apps.complete(model, partial, gamma=apps.DEFAULT_COMPLETE_GAMMA)[0]
    assert np.array_equal(editor.state.handles.params, expected.params)
    assert editor.state.selected is None and editor.status.startswith(f"Completed from handle {i}")
    editor.save()
    assert np.array_equal(load_handles(editor.state.output).params, expected.params)


def test_the_model_is_warmed_up_when_the_editor_starts(vae_path, data, tmp_path):
    """The first model action took 9.9 s cold (issue #18): one throw-away call runs in the background
    at start, leaves the set alone, and a click meanwhile waits for it instead of being refused."""
    from shapehandles.editor import jobs

    src = data / "shapes" / "toy03.json"
    editor = start_editor(src, tmp_path / "out.json", checkpoint=vae_path, port=0)
    try:
        assert editor.status.startswith(jobs.WARMING) or editor.status == jobs.READY
        assert editor.wait_ready(60) and editor.status == jobs.READY
        assert editor.state.undo_steps == 0 and np.array_equal(editor.state.handles.params, load_handles(src).params)
    finally:
        editor.close()
    editor = start_editor(src, tmp_path / "out.json", checkpoint=vae_path, port=0)
    try:
        with torch_threads():
            assert editor._jobs.submit(editor.sample, "Sampling...")  # queued behind the warm-up
            end = time.monotonic() + 60
            while not editor.status.startswith("Sampled") and time.monotonic() < end:
                time.sleep(0.02)
        assert editor.status == "Sampled a new shape (seed 1)." and editor.wait_ready(0)
    finally:
        editor.close()


def test_ctrl_c_during_the_warm_up_stops_cleanly(vae_path, data, tmp_path):
    """The command says what it loads, and stopping while the warm-up call runs exits 0 (no abort in torch)."""
    import os
    import re
    import signal
    import subprocess
    import sys

    from _processes import default_ctrl_c

    proc = subprocess.Popen(
        [sys.executable, "-m", "shapehandles.cli.main", "editor", str(data / "shapes" / "toy03.json"),
         "--checkpoint", str(vae_path), "--port", "0", "-o", str(tmp_path / "out.json")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONWARNINGS": "ignore"},
        preexec_fn=default_ctrl_c,
    )
    try:
        line = proc.stdout.readline()
        assert re.match(r"editor running at http://127\.0\.0\.1:\d+", line), line
        proc.send_signal(signal.SIGINT)  # the warm-up call has just started in the background
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
    assert proc.returncode == 0, err
    assert "editor stopped" in out
    assert err.strip() == f"loading 4 cuboid handles from {data / 'shapes' / 'toy03.json'}", err
