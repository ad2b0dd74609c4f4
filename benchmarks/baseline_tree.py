"""A baseline revision checked out beside this tree, for benchmarks that run old and new code in one run."""

from __future__ import annotations

import subprocess
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Baseline:
    tree: Path  # the worktree holding the baseline's code (its ``src`` goes on PYTHONPATH)
    rev: str  # the baseline, short hash
    head: str  # this tree's HEAD, short hash
    dirty: bool  # whether this tree's ``src`` has uncommitted changes

    def describe(self) -> str:
        """``this tree: HEAD[ + uncommitted changes]; baseline: REV`` for a results file."""
        return f"this tree: {self.head}{' + uncommitted changes' if self.dirty else ''}; baseline: {self.rev}"


def _git(*args: str) -> str:
    return subprocess.run(["git", "-C", str(REPO), *args], capture_output=True, text=True, check=True).stdout.strip()


@contextmanager
def baseline_tree(rev: str, where: Path) -> Iterator[Baseline]:
    """Check ``rev`` out as a git worktree at ``where`` for the block, and remove it after."""
    base = Baseline(where, _git("rev-parse", "--short", rev), _git("rev-parse", "--short", "HEAD"),
                    bool(_git("status", "--porcelain", "src")))
    subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", "-q", str(where), base.rev], check=True)
    try:
        yield base
    finally:
        subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(where)], check=False)
