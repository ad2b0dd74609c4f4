"""Faults on the output side (issue #18, slice A): outputs never clobber, never half-written.

Real processes on real files: a finished run is not replaced, an output is never one of the
command's inputs, files get the permissions of a plain ``open()`` under the umask, a full disk
(a real tmpfs when this machine lets us mount one, and a file-size limit everywhere) leaves
nothing behind and names the path, one point-file rule, a lost stdout is an error, and
``evaluate`` scores around a bad file.
"""

from __future__ import annotations

import json
import os
import resource
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from _train_fixtures import TINY, make_dataset
from conftest import assert_clean_failure, run_cli

from shapehandles import atomic
from shapehandles.errors import ShapeHandlesError
from shapehandles.handle_file import Frame, HandleSet, save_handles

BOX = [0, 0, 0, 0.5, 0.25, 0.1, 1, 0, 0, 0, 1, 0]
TETRA = "OFF\n4 4 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n"
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"}


def cli(*args, timeout: float = 120, **kw) -> subprocess.CompletedProcess:
    """``shapehandles ARGS`` as a real process; ``kw`` goes to ``subprocess.run`` (preexec_fn, ...)."""
    return subprocess.run([sys.executable, "-m", "shapehandles.cli.main", *map(str, args)],
                          capture_output=True, text=True, timeout=timeout, env=ENV, **kw)


def inproc(capsys, *argv) -> tuple[int, str, str]:
    """``shapehandles ARGV`` in this process (one torch import for many runs): exit code, stdout, stderr."""
    from shapehandles.cli.main import main as cli_main

    try:
        cli_main([str(a) for a in argv])
        code = 0
    except SystemExit as e:
        code = e.code
    out, err = capsys.readouterr()
    return code, out, err


def snapshot(folder: Path) -> dict[str, tuple[bytes, int]]:
    """Every file under ``folder``: its bytes and modification time (ns)."""
    return {str(p.relative_to(folder)): (p.read_bytes(), p.stat().st_mtime_ns) for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    """A tiny dataset, a finished parser run and a VAE run (3 iterations each)."""
    from shapehandles.train import preset, run

    d = tmp_path_factory.mktemp("faults")
    data = make_dataset(d / "data")
    tiny = {**TINY, "iterations": 3, "checkpoint_every": 3}
    return {
        "data": data,
        "parser": run(preset("cuboid-parse", data=data, out=d / "parser", **tiny), progress=False),
        "vae": run(preset("cuboid-vae", data=data, out=d / "vae", **tiny), progress=False),
    }


@pytest.fixture
def handles(tmp_path) -> Path:
    hs = HandleSet("cuboid", np.array([BOX, [0.4, 0.3, 0, 0.1, 0.2, 0.1, 1, 0, 0, 0, 1, 0]]),
                   frame=Frame(np.array([10.0, 0.0, 0.0]), 2.0))
    return save_handles(hs, tmp_path / "h.json")


# --- 1. a finished run is never replaced silently ----------------------------------------


def test_train_refuses_a_folder_that_holds_a_run_and_touches_nothing(runs, tmp_path):
    run_dir = tmp_path / "R"
    shutil.copytree(runs["parser"], run_dir)
    before = snapshot(run_dir)
    p = cli("train", "--no-progress", "cuboid-ae", "--data", runs["data"], "-o", run_dir, "--iterations", "3")
    assert_clean_failure(p, str(run_dir), "--resume", "--overwrite")
    assert p.returncode == 2
    assert snapshot(run_dir) == before


def test_train_overwrite_replaces_the_run_and_leaves_nothing_stale(runs, tmp_path):
    run_dir = tmp_path / "R"
    shutil.copytree(runs["parser"], run_dir)
    (run_dir / "loss_curve.png").write_bytes(b"old curve")
    p = cli("train", "--no-progress", "--overwrite", "cuboid-ae", "--data", runs["data"], "-o", run_dir,
            *[f"--{k.replace('_', '-')}={v}" for k, v in {**TINY, "iterations": 2, "checkpoint_every": 2}.items()])
    assert p.returncode == 0, p.stderr
    assert json.loads((run_dir / "config.json").read_text())["preset"] == "cuboid-ae"
    rows = [json.loads(x) for x in (run_dir / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows] == [1, 2, 3, 4]  # only the new run's rows
    assert (run_dir / "loss_curve.png").read_bytes() != b"old curve"


@pytest.mark.parametrize("extra,needle", [(["--resume", "--overwrite"], "give one"), ([], "dataset folder")])
def test_train_refuses_contradictory_flags_and_writing_into_its_data(runs, capsys, extra, needle):
    data = runs["data"]
    out = data if needle == "dataset folder" else runs["parser"]
    before = snapshot(out)
    code, _, err = inproc(capsys, "train", "--no-progress", *extra, "cuboid-ae", "--data", data, "-o", out)
    assert code == 2 and needle in err, err
    assert snapshot(out) == before


def test_train_under_torchrun_refuses_on_every_rank_without_hanging(runs, tmp_path):
    """Both ranks refuse before the process group forms: a prompt non-zero exit, no deadlock."""
    run_dir = tmp_path / "R"
    shutil.copytree(runs["parser"], run_dir)
    before = snapshot(run_dir)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    torchrun = Path(sys.executable).with_name("torchrun")
    p = subprocess.run([str(torchrun), "--nproc-per-node", "2", "--master-port", str(port), "-m", "shapehandles.cli.main",
                        "train", "--no-progress", "cuboid-parse", "--data", str(runs["data"]), "-o", str(run_dir),
                        "--device", "cpu"], capture_output=True, text=True, timeout=150, env=ENV)
    assert p.returncode != 0
    # Every rank refuses on its own; once the first has exited, torchrun stops the others, so a slower
    # rank may be stopped before it prints its line (it was, now and then, on a busy 2-core machine).
    assert p.stderr.count("already holds a run") >= 1, p.stderr[-2000:]
    assert snapshot(run_dir) == before


# --- 2. an output is never one of the inputs, and has the suffix of what is written ------


def test_outputs_equal_to_an_input_are_refused_and_the_input_is_intact(runs, handles, tmp_path, capsys):
    mesh = tmp_path / "m.ply"
    mesh.write_text("ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
                    "element face 4\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n"
                    "3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n")
    link = tmp_path / "link.ply"
    link.symlink_to(mesh)
    hard = tmp_path / "hard.json"
    os.link(handles, hard)
    edit_dir = tmp_path / "editing"
    edit_dir.mkdir()
    shutil.copy(handles, edit_dir / "result.json")
    cases = [
        (["spheremesh", mesh, "-o", tmp_path / "s.json", "--ply", mesh], mesh),
        (["spheremesh", mesh, "-o", tmp_path / "s.json", "--ply", link], mesh),  # through a symlink
        (["evaluate", "--pred", handles, "--gt", handles, "--out", hard], handles),  # a hard link of an input
            (["edit", "--checkpoint", runs["vae"], edit_dir / "result.json", handles, "-o", edit_dir], edit_dir / "result.json"),
    ]
    for argv, victim in cases[:-1]:
        before = victim.read_bytes()
        code, _, err = inproc(capsys, *argv)
        assert code == 2 and len(err.strip().splitlines()) == 1 and "is the input" in err, (argv, err)
        assert victim.read_bytes() == before, argv
    before = (edit_dir / "result.json").read_bytes()
    p = cli(*cases[-1][0])  # a real process, refused only once the result is computed, before it lands
    assert_clean_failure(p, "is the input", str(edit_dir / "result.json"))
    assert p.returncode == 2 and (edit_dir / "result.json").read_bytes() == before
    assert sorted(x.name for x in edit_dir.iterdir()) == ["result.json"]  # edit wrote nothing at all
    assert not (tmp_path / "s.json").exists()


@pytest.mark.parametrize("argv,needle", [
    (["parse", "{mesh}", "--checkpoint", "{parser}", "-o", "{mesh}"], ".json"),
    (["spheremesh", "{mesh}", "-o", "{mesh}"], ".json"),
    (["spheremesh", "{mesh}", "-o", "{d}/s.json", "--ply", "{d}/s.obj"], ".ply"),
    (["fit-cuboids", "{mesh}", "--segmentation", "{d}/x.seg", "-o", "{d}/f.obj"], ".json"),
    (["export", "{h}", "-o", "{h}"], ".glb, .obj or .ply"),
    (["render", "{h}", "-o", "{d}/r.jpg"], ".png"),
    (["gallery", "{h}", "-o", "{d}/g.jpg"], ".png"),
    (["evaluate", "--pred", "{h}", "--gt", "{h}", "--out", "{d}/report.md"], ".json"),
    (["sample", "--checkpoint", "{vae}", "-o", "{h}"], "existing file"),
])
def test_outputs_of_the_wrong_kind_are_refused_before_any_work(runs, handles, tmp_path, capsys, argv, needle):
    """Including the issue's ``parse m.obj -o m.obj`` and ``spheremesh m.obj -o m.obj``: the mesh stays a mesh."""
    mesh = tmp_path / "m.off"
    mesh.write_text(TETRA)
    (tmp_path / "x.seg").write_text("0\n0\n1\n1\n")
    fill = {"mesh": mesh, "parser": runs["parser"], "vae": runs["vae"], "h": handles, "d": tmp_path}
    before = snapshot(tmp_path)
    code, _, err = inproc(capsys, *[a.format(**{k: str(v) for k, v in fill.items()}) for a in argv])
    assert code == 2 and len(err.strip().splitlines()) == 1 and needle in err, err
    assert snapshot(tmp_path) == before


# --- 4. permissions: what a plain open() would give ----------------------------------------


@pytest.mark.parametrize("umask", [0o022, 0o002, 0o077])
def test_atomic_writes_get_the_umask_permissions_of_a_plain_open(tmp_path, umask):
    old = os.umask(umask)
    try:
        with open(tmp_path / "plain.txt", "w") as f:
            f.write("x")
        os.mkdir(tmp_path / "plain_dir")
        atomic.write_text(tmp_path / "a.txt", "x")
        with atomic.atomic_path(tmp_path / "b.png") as tmp:
            tmp.write_bytes(b"x")
        with atomic.atomic_folder(tmp_path / "results") as stage:
            atomic.write_text(stage / "c.json", "{}")
    finally:
        os.umask(old)

    def mode(p: Path) -> int:
        return p.stat().st_mode & 0o777

    assert mode(tmp_path / "plain.txt") == 0o666 & ~umask
    for name in ("a.txt", "b.png", "results/c.json"):
        assert mode(tmp_path / name) == 0o666 & ~umask, name
    assert mode(tmp_path / "results") == mode(tmp_path / "plain_dir") == 0o777 & ~umask


def test_replacing_a_file_keeps_its_mode_as_open_would(tmp_path):
    p = tmp_path / "shared.json"
    p.write_text("old")
    p.chmod(0o640)
    atomic.write_text(p, "new")
    assert p.read_text() == "new" and p.stat().st_mode & 0o777 == 0o640


def test_command_outputs_follow_the_umask_of_the_process(handles, tmp_path, capsys):
    for umask, want in ((0o022, 0o644), (0o002, 0o664)):
        out = tmp_path / f"x{umask:o}.glb"
        old = os.umask(umask)
        try:
            code, _, err = inproc(capsys, "export", handles, "-o", out)
        finally:
            os.umask(old)
        assert code == 0, err
        assert out.stat().st_mode & 0o777 == want


# --- 6. a full disk leaves nothing half-written and names the path --------------------------


def fsize_limit(limit: int):
    return lambda: resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))


def test_sample_under_a_file_size_limit_writes_all_or_nothing(runs, tmp_path, capsys):
    """samples.png (~180 kB) exceeds the limit while the 32 handle and GLB files fit: before the
    fix 32 files were left without samples.png or metrics.json."""
    new, old = tmp_path / "new", tmp_path / "old"
    old.mkdir()
    (old / "keep.txt").write_text("mine")
    for out in (new, old):
        p = cli("sample", "--checkpoint", runs["vae"], "-n", "16", "-o", out, preexec_fn=fsize_limit(50_000))
        assert_clean_failure(p, f"cannot write {out / 'samples.png'}", "file too large")
    assert sorted(os.listdir(tmp_path)) == ["old"]
    assert sorted(os.listdir(old)) == ["keep.txt"]
    code, _, err = inproc(capsys, "sample", "--checkpoint", runs["vae"], "-n", "16", "-o", old)  # no limit: all lands
    assert code == 0, err
    assert len(os.listdir(old)) == 1 + 16 + 16 + 2


def test_a_failed_write_names_the_path(handles, tmp_path):
    out = tmp_path / "x.glb"
    p = cli("export", handles, "-o", out, preexec_fn=fsize_limit(500))
    assert_clean_failure(p, f"cannot write {out}", "file too large")
    assert os.listdir(tmp_path) == ["h.json"]


def test_the_metrics_log_names_itself_when_the_disk_is_full():
    from shapehandles.train import metrics

    with pytest.raises(ShapeHandlesError, match="cannot write /dev/full: No space left on device"):
        metrics.append(Path("/dev/full"), {"step": 1})


@pytest.fixture
def full_disk(tmp_path):
    """A 64 kB tmpfs (needs root and a kernel that allows the mount; else skipped)."""
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    try:
        p = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mnt)], capture_output=True, text=True)
    except FileNotFoundError:
        pytest.skip("no mount command to make a small tmpfs")
    if p.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({p.stderr.strip() or p.returncode}); the RLIMIT_FSIZE tests cover it")
    yield mnt
    subprocess.run(["umount", str(mnt)], check=True)


def test_sample_and_export_on_a_real_full_disk(runs, handles, full_disk):
    out = full_disk / "samples"
    p = cli("sample", "--checkpoint", runs["vae"], "-n", "16", "-o", out)
    assert_clean_failure(p, str(out), "no space left on device")
    assert os.listdir(full_disk) == []
    fd = os.open(full_disk / "fill", os.O_WRONLY | os.O_CREAT)
    with pytest.raises(OSError, match="No space left"):  # fill what is left
        while True:
            os.write(fd, b"\0" * 4096)
    os.close(fd)
    p = cli("export", handles, "-o", full_disk / "x.glb")
    assert_clean_failure(p, f"cannot write {full_disk / 'x.glb'}", "no space left on device")
    assert os.listdir(full_disk) == ["fill"]
    mesh = full_disk.parent / "t.off"
    mesh.write_text(TETRA)
    p = cli("spheremesh", mesh, "-o", full_disk.parent / "s.json", "--ply", full_disk / "s.ply", "--min-spheres", "3",
            "--max-spheres", "4", "--samples", "2000")
    assert_clean_failure(p, f"cannot write {full_disk / 's.ply'}", "no space left on device")
    assert not (full_disk.parent / "s.json").exists()  # the JSON and its PLY land together or not at all


def test_an_error_inside_a_results_folder_leaves_no_trace(tmp_path):
    with pytest.raises(ShapeHandlesError, match="boom"):
        with atomic.atomic_folder(tmp_path / "out") as stage:
            atomic.write_text(stage / "a.json", "{}")
            raise ShapeHandlesError("boom")
    assert os.listdir(tmp_path) == []


# --- 7. one point-file rule, an empty set is refused, a lost stdout is an error -------------


def test_point_files_follow_one_rule_whatever_the_format(runs, tmp_path, capsys):
    pts = np.random.default_rng(0).normal(size=(200, 4))
    np.save(tmp_path / "p4.npy", pts)
    np.savetxt(tmp_path / "p4.txt", pts)
    np.save(tmp_path / "p2.npy", pts[:, :2])
    np.savetxt(tmp_path / "p2.txt", pts[:, :2])
    outs = {}
    for name in ("p4.npy", "p4.txt"):
        code, _, err = inproc(capsys, "parse", tmp_path / name, "--checkpoint", runs["parser"], "-o", tmp_path / f"{name}.json")
        assert code == 0, err
        outs[name] = json.loads((tmp_path / f"{name}.json").read_text())["params"]
    np.testing.assert_allclose(outs["p4.npy"], outs["p4.txt"], atol=1e-6)  # the same xyz, the 4th column dropped
    for name in ("p2.npy", "p2.txt"):
        code, _, err = inproc(capsys, "parse", tmp_path / name, "--checkpoint", runs["parser"], "-o", tmp_path / f"{name}.json")
        assert code == 2 and len(err.strip().splitlines()) == 1, err
        assert name in err and "at least 3 columns" in err and "(200, 2)" in err, err
    _, out, _ = inproc(capsys, "parse", "--help")
    assert "at least 3 columns" in " ".join(out.split())


def test_render_refuses_a_set_with_no_existing_handle_like_export(tmp_path, capsys):
    empty = save_handles(HandleSet("cuboid", np.array([BOX]), np.array([0.2])), tmp_path / "e.json")
    for cmd, out in (("render", tmp_path / "e.png"), ("export", tmp_path / "e.glb")):
        code, _, err = inproc(capsys, cmd, empty, "-o", out)
        assert code == 2 and "no existing handle" in err, err
        assert not out.exists()


def test_a_closed_or_full_stdout_is_one_clear_error(handles):
    p = cli("info", handles, "--samples", "1000", preexec_fn=lambda: os.close(1))
    assert_clean_failure(p, "standard output is closed")
    assert p.returncode == 2
    with open("/dev/full", "w") as full:
        p = subprocess.run([sys.executable, "-m", "shapehandles.cli.main", "info", str(handles), "--samples", "1000"],
                           stdout=full, stderr=subprocess.PIPE, text=True, timeout=60, env=ENV)
    assert_clean_failure(p, "standard output", "no space left on device")


# --- evaluate scores around a bad file; export overlays the source by default --------------


def test_evaluate_scores_the_rest_lists_the_bad_file_and_exits_2(tmp_path):
    pred, gt = tmp_path / "pred", tmp_path / "gt"
    for k in ("a", "b", "c"):
        save_handles(HandleSet("cuboid", np.array([BOX])), gt / f"{k}.json")
    save_handles(HandleSet("cuboid", np.array([BOX])), pred / "a.json")
    save_handles(HandleSet("cuboid", np.array([BOX])), pred / "c.json")
    (pred / "b.json").write_text('{"format": "shapehandles/1", "type": "cuboid", "params": [[NaN]]}')
    out = tmp_path / "report.json"
    p = cli("evaluate", "--pred", pred, "--gt", gt, "--out", out, "--quiet")
    assert_clean_failure(p, "1 of 3", str(pred / "b.json"))
    assert p.returncode == 2
    rep = json.loads(out.read_text())
    assert sorted(r["id"] for r in rep["rows"]) == ["a", "c"] and all(r["iou"] == 1.0 for r in rep["rows"])
    assert [f["id"] for f in rep["failed"]] == ["b"] and "b.json" in rep["failed"][0]["error"]
    assert "| all | 2 |" in p.stdout and str(pred / "b.json") in out.with_suffix(".md").read_text()


def test_export_writes_the_source_frame_by_default(handles, tmp_path, capsys):
    import trimesh

    code, out, err = inproc(capsys, "export", handles, "-o", tmp_path / "src.obj")
    assert code == 0 and "source frame" in out, err
    code, out, err = inproc(capsys, "export", handles, "-o", tmp_path / "can.obj", "--canonical")
    assert code == 0 and "canonical frame" in out, err
    src = trimesh.load(tmp_path / "src.obj", process=False).vertices
    can = trimesh.load(tmp_path / "can.obj", process=False).vertices
    np.testing.assert_allclose(src, 2.0 * can + [10.0, 0.0, 0.0], atol=1e-5)  # x_source = scale * x + center


@pytest.mark.parametrize("writer", ["file", "folder"])
def test_a_stop_raised_as_the_temporary_is_created_leaves_nothing(tmp_path, monkeypatch, writer):
    """Python raises a signal handler's exception (Ctrl-C, a worker's SIGTERM) right after a call
    returns, so a stop can land between creating the temporary and holding its name (seen in CI:
    a `.tmp.json` left behind). Emulated here: the creating call succeeds, then the stop is raised."""
    name = "open" if writer == "file" else "mkdir"
    real = getattr(os, name)

    def then_stop(*args, **kwargs):
        out = real(*args, **kwargs)
        if writer == "file":
            os.close(out)
        raise KeyboardInterrupt

    monkeypatch.setattr(atomic.os, name, then_stop)
    with pytest.raises(KeyboardInterrupt):
        if writer == "file":
            atomic.write_text(tmp_path / "out.json", "{}")
        else:
            with atomic.atomic_folder(tmp_path / "out"):
                pass
    monkeypatch.setattr(atomic.os, name, real)
    assert sorted(p.name for p in tmp_path.iterdir()) == []
