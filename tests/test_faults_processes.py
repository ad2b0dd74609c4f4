"""Faults around processes and disks, with real processes: workers and background jobs die with
the command that started them and never write after it; SIGTERM stops a command like Ctrl-C;
a disk that fills up during ``prepare`` leaves valid records and a run that resumes."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from _processes import live_processes, wait_until
from conftest import assert_clean_failure, run_cli

from shapehandles.data import workers
from shapehandles.data.prepare import RecordSettings, process_item, record_paths
from shapehandles.data.sources import procedural
from shapehandles.handle_file import load_handles

CLI = [sys.executable, "-m", "shapehandles.cli.main"]


def finished(out: Path) -> list[Path]:
    shapes = out / "shapes"
    return sorted(p for p in shapes.glob("procedural_*.json")) if shapes.is_dir() else []


def listing(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


@pytest.mark.skipif(not Path("/proc/self/cmdline").exists(), reason="needs /proc to find the workers")
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM], ids=["kill-9", "sigterm"])
def test_prepare_workers_die_with_their_parent(tmp_path, sig):
    out = tmp_path / f"ds_{sig.name}"
    err_file = tmp_path / "stderr.txt"  # a file, not a pipe: orphans holding a pipe would block reading it
    with open(err_file, "w") as err_out:
        proc = subprocess.Popen([*CLI, "prepare", "procedural", "-o", str(out), "--count", "400", "--points", "256",
                                 "--workers", "2", "--quiet"], stdout=subprocess.DEVNULL, stderr=err_out)
    try:
        assert wait_until(lambda: len(finished(out)) >= 3 or proc.poll() is not None, 120)
        assert len(live_processes(str(out))) == 3, "the parent and its two workers must be running"
        os.kill(proc.pid, sig)
        code = proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
    err = err_file.read_text()
    if sig == signal.SIGTERM:
        assert code == 130, err
        assert_clean_failure(subprocess.CompletedProcess([], code, "", err), "interrupted")
    assert wait_until(lambda: not live_processes(str(out)), 5.0), f"orphans: {live_processes(str(out))}"
    before = listing(out / "shapes")
    time.sleep(1.0)
    assert listing(out / "shapes") == before, "nothing may be written after the workers are gone"
    assert 3 <= len(finished(out)) < 400, "the run must be stopped half-way for this test to mean anything"
    assert not [n for n in before if n.startswith(".")], f"temporaries left behind: {before}"
    for js in finished(out):  # every finished record is whole: its points came first
        assert np.load(js.with_name(js.name[: -len(".json")] + ".points.npy")).shape == (256, 3)


def test_an_orphaned_worker_writes_nothing(tmp_path, monkeypatch):
    """The fallback where the kernel gives no parent-death signal: the pid check before each write."""
    item = procedural.list_items(1, seed=0)[0]
    settings = RecordSettings("procedural", points=64)
    (tmp_path / "shapes").mkdir()
    (tmp_path / "failed").mkdir()
    monkeypatch.setattr(workers, "_parent", os.getppid() + 1)  # started by a process that is gone now
    with pytest.raises(workers.Orphaned):
        process_item(item, settings, tmp_path)
    assert listing(tmp_path / "shapes") == [] and listing(tmp_path / "failed") == []
    monkeypatch.setattr(workers, "_parent", os.getppid())  # its parent is alive: the record is written
    assert process_item(item, settings, tmp_path) == (item.id, None)
    assert all(p.is_file() for p in record_paths(tmp_path, item.id)[:2])


def test_binding_to_a_parent_that_is_gone_says_so():
    """A spawned child (the demo's training) binds to the pid that started it; a wrong one is refused."""
    code = "import os, sys\nfrom shapehandles.lifeline import bind_to\nsys.exit(10 * bind_to(os.getppid()) + bind_to(os.getppid() + 1))\n"
    assert subprocess.run([sys.executable, "-c", code], timeout=60).returncode == 10


def test_the_parent_watch_ends_a_process_whose_parent_is_gone():
    """Where there is no parent-death signal, a thread sees ``os.getppid()`` change and sends SIGTERM."""
    code = "import os, time\nfrom shapehandles.lifeline import watch_parent\nwatch_parent(os.getppid() + 1, 0.05)\ntime.sleep(60)\n"
    t0 = time.time()
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, timeout=60)
    assert proc.returncode == -signal.SIGTERM and time.time() - t0 < 30


def _mount_tmpfs(path: Path, size: str) -> None:
    path.mkdir()
    try:
        res = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)], capture_output=True, text=True)
    except FileNotFoundError:
        pytest.skip("no mount command")
    if res.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here (needs root): {res.stderr.strip()}")


def test_prepare_on_a_disk_that_fills_up(tmp_path):
    ref, disk = tmp_path / "ref", tmp_path / "disk"
    args = ["--count", "40", "--points", "1024", "--workers", "2", "--quiet"]
    assert run_cli("prepare", "procedural", "-o", ref, *args).returncode == 0
    _mount_tmpfs(disk, "400k")  # room for about half the records
    try:
        full = run_cli("prepare", "procedural", "-o", disk / "ds", *args)
        assert_clean_failure(full, "No space left on device", str(disk / "ds"))
        shapes = disk / "ds" / "shapes"
        names = listing(shapes)
        assert not [n for n in names if n.startswith(".")], f"temporaries left behind: {names}"
        done = finished(disk / "ds")
        assert 1 <= len(done) < 40, "the disk must fill up half-way for this test to mean anything"
        for js in done:  # no corrupted record
            assert load_handles(js).meta["id"] == js.stem
            assert (ref / "shapes" / js.name).read_bytes() == js.read_bytes()
            pts = js.with_name(js.stem + ".points.npy")
            assert pts.read_bytes() == (ref / "shapes" / pts.name).read_bytes()
        assert listing(disk / "ds" / "failed") == [], "a full disk is not the shapes' fault"
        subprocess.run(["mount", "-o", "remount,size=16m", str(disk)], check=True)
        again = run_cli("prepare", "procedural", "-o", disk / "ds", *args)
        assert again.returncode == 0, again.stderr
        m = json.loads((disk / "ds" / "manifest.json").read_text())
        assert m["counts"]["done"] == 40 and m["last_run"]["processed"] == 40 - len(done)
        assert listing(shapes) == listing(ref / "shapes")
        assert all((ref / "shapes" / n).read_bytes() == (shapes / n).read_bytes() for n in listing(shapes))
    finally:
        subprocess.run(["umount", str(disk)], capture_output=True)



def test_workers_load_libigl_before_they_can_be_stopped():
    """A SIGTERM while libigl's nanobind module initialises aborts with a C++ 'terminate' message
    (seen in CI in the sigterm case above), so a worker imports it before it installs its handler.
    Checked from a fresh parent, which has not imported libigl itself."""
    code = ("import sys\nfrom shapehandles.data import workers\nassert 'igl' not in sys.modules\n"
            "pool = workers.start_pool(1)\nprint(pool.submit(eval, \"'igl' in __import__('sys').modules\").result(120))\n"
            "workers.stop_pool(pool)\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "True"


def test_a_second_sigterm_does_not_cut_a_workers_clean_up(tmp_path):
    """The pool's own clean-up sends a stopping worker a second SIGTERM (seen in CI: a temporary
    left behind): the worker must finish unwinding, so its atomic writes remove their temporaries."""
    marker = tmp_path / "cleaned"
    code = ("import os, signal, sys, time\nfrom shapehandles.data import workers\n"
            "signal.signal(signal.SIGTERM, workers._on_sigterm)\n"
            "def shape():\n    try:\n        os.kill(os.getpid(), signal.SIGTERM)\n        time.sleep(30)\n"
            "    finally:\n        os.kill(os.getpid(), signal.SIGTERM)\n        time.sleep(0.05)\n"
            f"        open({str(marker)!r}, 'w').write('yes')\n"
            "workers.run_guarded(shape)\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM, proc.stderr
    assert marker.read_text() == "yes", "the second SIGTERM cut the clean-up short"
