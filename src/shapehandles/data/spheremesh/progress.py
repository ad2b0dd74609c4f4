"""Stage-by-stage progress of one sphere-mesh run, on stderr.

A one-line tqdm status (stage, detail, elapsed time) that is shown only when stderr is a
terminal: piped or captured runs (tests, ``prepare`` workers, cluster logs) print nothing, and
the line is erased when the run ends or fails, so an error still reads as one line. Stages:
``load``, ``repair``, ``simplify`` (large inputs only), ``decimate`` and ``Hausdorff`` (one step
per sphere count tried).
"""

from __future__ import annotations

import sys


class Progress:
    """Use as a context manager; :meth:`stage` marks the start of each stage."""

    def __init__(self, enabled: bool | None = None):
        """``enabled=None``: on when stderr is a terminal."""
        from tqdm import tqdm

        self.bar = tqdm(
            file=sys.stderr,
            disable=None if enabled is None else not enabled,
            leave=False,
            desc="start",
            bar_format="sphere-mesh {desc} [{elapsed}]",
        )

    def stage(self, name: str, detail: str = "") -> None:
        """Show ``name: detail`` until the next stage."""
        self.bar.set_description_str(f"{name}: {detail}" if detail else name)

    def close(self) -> None:
        self.bar.close()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
