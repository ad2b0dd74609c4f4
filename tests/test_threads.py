"""Thread policy: every core the process may use, split among siblings, overridable."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from shapehandles.errors import ShapeHandlesError
from shapehandles.threads import ENV, available_cores, threads_for


def test_default_is_the_affinity_mask_split_among_processes(monkeypatch):
    monkeypatch.delenv(ENV, raising=False)
    cores = len(os.sched_getaffinity(0))
    assert available_cores() == cores and threads_for() == cores
    assert threads_for(2) == max(1, cores // 2) and threads_for(10 * cores) == 1


def test_override_wins_and_bad_values_are_refused(monkeypatch):
    monkeypatch.setenv(ENV, "3")
    assert threads_for() == 3 and threads_for(4) == 3
    for bad in ("0", "-2", "two"):
        monkeypatch.setenv(ENV, bad)
        with pytest.raises(ShapeHandlesError, match=ENV):
            threads_for()


def run_cli_env(env_extra: dict[str, str], pin_one_core: bool = False) -> subprocess.CompletedProcess:
    """``shapehandles --version`` in a fresh process; prints the OMP_NUM_THREADS it chose."""
    pin = "os.sched_setaffinity(0, {min(os.sched_getaffinity(0))}); " if pin_one_core else ""
    code = (f"import os; {pin}from shapehandles.cli.main import main; main(['--version']); "
            "print(os.environ['OMP_NUM_THREADS'])")
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_NUM_THREADS", ENV)}
    return subprocess.run([sys.executable, "-c", code], env={**env, **env_extra}, capture_output=True, text=True)


def test_the_cli_takes_every_allowed_core_before_torch_starts():
    r = run_cli_env({})
    assert r.returncode == 0 and r.stdout.split()[-1] == str(len(os.sched_getaffinity(0)))
    assert run_cli_env({}, pin_one_core=True).stdout.split()[-1] == "1"  # a taskset / SLURM mask counts
    assert run_cli_env({ENV: "5"}).stdout.split()[-1] == "5"


def test_a_bad_override_is_one_line_and_exit_2():
    r = run_cli_env({ENV: "lots"})
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and ENV in r.stderr and "Traceback" not in r.stderr


def test_map_rows_covers_the_rows_in_order_at_any_thread_count(monkeypatch):
    from shapehandles.threads import map_rows

    for threads in ("1", "2", "3"):
        monkeypatch.setenv(ENV, threads)
        for n in (0, 1, 5000, 10001):
            parts = map_rows(lambda s: list(range(n))[s], n, min_rows=1000)
            assert [x for p in parts for x in p] == list(range(n))
            assert len(parts) == max(1, min(int(threads), n // 1000))


def test_beside_runs_now_or_later_and_keeps_its_error(monkeypatch):
    from shapehandles.threads import beside

    for threads in ("1", "2"):
        monkeypatch.setenv(ENV, threads)
        calls = []
        result = beside(lambda: calls.append(1) or 42)
        if threads == "1":
            assert calls == []  # one thread: it runs where its result is asked for, as written there
        assert result() == 42 and calls == [1]
        failing = beside(lambda: 1 / 0)
        with pytest.raises(ZeroDivisionError):
            failing()


def test_a_forked_child_starts_its_own_pool():
    """The pool's threads do not survive a fork (prepare's workers are forked): the child makes its own."""
    code = ("import os, sys\nos.environ['SHAPEHANDLES_THREADS'] = '2'\nfrom shapehandles.threads import map_rows\n"
            "map_rows(lambda s: s, 4096)\npid = os.fork()\nif pid == 0:\n"
            "    print(len(map_rows(lambda s: s, 4096)), flush=True); os._exit(0)\nos.waitpid(pid, 0)\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and proc.stdout.strip() == "2", proc.stderr
