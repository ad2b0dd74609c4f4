"""Test helpers for real processes: find them in /proc, wait for a condition."""

from __future__ import annotations

import time
from pathlib import Path


def live_processes(marker: str) -> list[int]:
    """Pids of live (not zombie) processes whose command line contains ``marker``."""
    pids = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            cmdline = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            state = (d / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except (OSError, IndexError):
            continue
        if marker in cmdline and state != "Z":
            pids.append(int(d.name))
    return pids


def wait_until(cond, timeout: float, step: float = 0.05) -> bool:
    """Poll ``cond()`` for up to ``timeout`` seconds; whether it came true."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        if cond():
            return True
        time.sleep(step)
    return cond()
