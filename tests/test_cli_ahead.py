"""``cli.ahead``: a mesh read and sampled in a forked child while torch loads gives exactly the
plain call's points, and every way the child can fail falls back to the plain call.

The forking cases run in fresh interpreters (this one has torch loaded, where ``ahead`` never forks).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import trimesh

from shapehandles.cli.ahead import ahead, can_fork
from shapehandles.cli.main import main as cli_main
from shapehandles.data.points import read_points

pytestmark = pytest.mark.skipif(
    not sys.platform.startswith("linux") or len(os.sched_getaffinity(0)) < 2, reason="ahead forks on Linux with 2+ cores only"
)


def soup(path):
    """Two overlapping boxes as one open soup (its inner faces must not be sampled)."""
    a = trimesh.creation.box((1.0, 0.4, 0.4))
    b = trimesh.creation.box((0.4, 1.0, 0.4))
    m = trimesh.util.concatenate([a, b])
    m.faces = m.faces[:-1]  # one hole: not closed, so the visible-surface sampler runs
    m.export(path)
    return path


def run_script(body: str, *args) -> dict:
    """Run ``body`` in a fresh interpreter (no torch) and return the JSON it prints last."""
    prelude = "import json, os, signal, sys, time\nimport numpy as np\nfrom shapehandles.cli.ahead import ahead, can_fork\n"
    proc = subprocess.run([sys.executable, "-c", prelude + textwrap.dedent(body), *map(str, args)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_a_forked_read_gives_the_plain_calls_points(tmp_path):
    path = soup(tmp_path / "soup.obj")
    out = run_script("""
        from shapehandles.data.points import read_points
        assert can_fork() and "torch" not in sys.modules
        with ahead(read_points, sys.argv[1], 3000, 7) as pending:
            pts = pending.result()
        np.save(sys.argv[2], pts)
        print(json.dumps({"from_child": pending.from_child, "igl_here": "igl" in sys.modules}))
    """, path, tmp_path / "forked.npy")
    assert out == {"from_child": True, "igl_here": False}  # the sampling (and libigl) stayed in the child
    forked = np.load(tmp_path / "forked.npy")
    plain = read_points(path, 3000, 7)
    assert forked.dtype == plain.dtype and np.array_equal(forked, plain)


def test_a_failing_child_gives_the_plain_calls_error(tmp_path):
    out = run_script("""
        from shapehandles.data.points import read_points
        with ahead(read_points, sys.argv[1], 100, 0) as pending:
            try:
                pending.result()
            except Exception as e:
                print(json.dumps({"error": f"{type(e).__name__}: {e}", "from_child": pending.from_child}))
    """, tmp_path / "nope.obj")
    with pytest.raises(Exception) as plain:
        read_points(tmp_path / "nope.obj", 100, 0)
    assert out == {"error": f"{type(plain.value).__name__}: {plain.value}", "from_child": False}


def test_a_child_killed_by_a_signal_falls_back_to_the_plain_call():
    out = run_script("""
        parent = os.getpid()
        def work():
            if os.getpid() != parent:
                os.kill(os.getpid(), signal.SIGKILL)
            return np.arange(6.0).reshape(2, 3)
        with ahead(work) as pending:
            print(json.dumps({"result": pending.result().tolist(), "from_child": pending.from_child}))
    """)
    assert out == {"result": [[0, 1, 2], [3, 4, 5]], "from_child": False}


def test_leaving_the_block_stops_and_reaps_a_running_child():
    out = run_script("""
        with ahead(time.sleep, 60) as pending:
            pid = pending._pid
        try:
            os.kill(pid, 0)
            alive = True
        except ProcessLookupError:
            alive = False
        print(json.dumps({"forked": pid is not None, "alive": alive}))
    """)
    assert out == {"forked": True, "alive": False}


def test_no_child_once_torch_is_loaded(tmp_path):
    import torch  # noqa: F401 - what the rule is about

    path = soup(tmp_path / "soup.obj")
    assert not can_fork()
    with ahead(read_points, path, 500, 1) as pending:
        assert pending._pid is None
        assert np.array_equal(pending.result(), read_points(path, 500, 1)) and not pending.from_child


def test_parse_gives_the_same_file_with_and_without_the_child(tmp_path):
    """``shapehandles parse`` as a process (the child samples the soup) and in this process (no child)."""
    path = soup(tmp_path / "soup.obj")
    args = ["parse", str(path), "--category", "chair", "--handles", "cuboid", "--up", "auto"]
    proc = subprocess.run([sys.executable, "-m", "shapehandles.cli.main", *args, "-o", str(tmp_path / "forked.json")],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    cli_main([*args, "-o", str(tmp_path / "plain.json")])
    forked, plain = (json.loads((tmp_path / f"{n}.json").read_text()) for n in ("forked", "plain"))
    assert forked == plain


def test_an_interrupt_while_waiting_for_the_child_stops_it_cleanly():
    """Ctrl-C (here SIGALRM raising KeyboardInterrupt) during ``result()``: no error from the clean-up, child reaped."""
    out = run_script("""
        def interrupt(*_):
            raise KeyboardInterrupt
        signal.signal(signal.SIGALRM, interrupt)
        signal.setitimer(signal.ITIMER_REAL, 0.5)
        try:
            with ahead(time.sleep, 60) as pending:
                pid = pending._pid
                pending.result()
        except KeyboardInterrupt:
            interrupted = True
        try:
            os.kill(pid, 0)
            alive = True
        except ProcessLookupError:
            alive = False
        print(json.dumps({"interrupted": interrupted, "alive": alive}))
    """)
    assert out == {"interrupted": True, "alive": False}
