"""Open a handle file in the browser editor (drag, rotate, resize; adapt with a VAE)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import tyro


def main(
    handles: Annotated[tyro.conf.Positional[Path], tyro.conf.arg(metavar="HANDLES")],
    checkpoint: Annotated[Path | None, tyro.conf.arg(metavar="CKPT")] = None,
    output: Annotated[Path | None, tyro.conf.arg(aliases=("-o",), metavar="OUT.json")] = None,
    port: int = 8080,
    host: str = "127.0.0.1",
    plain_lighting: bool = False,
) -> None:
    """Serve an editor for HANDLES at http://HOST:PORT until Ctrl-C.

    Args:
        handles: a shapehandles/1 handle file.
        checkpoint: a VAE checkpoint; enables "Adapt rest of shape", "Sample" and "Complete".
        output: where "Save" writes the edited set (default: HANDLES with suffix .edited.json).
        port: the port to serve on (the next free one if it is taken; 0 picks any).
        host: the address to bind; the default serves this machine only.
        plain_lighting: no environment map or shadows, for browsers without a GPU (software WebGL).
    """
    import time

    from shapehandles.editor.app import start_editor

    out = output if output is not None else handles.with_name(handles.name.removesuffix(".json") + ".edited.json")
    editor = start_editor(
        handles, out, checkpoint=checkpoint, host=host, port=port, plain_lighting=plain_lighting, verbose=True
    )
    shown = "localhost" if host in ("0.0.0.0", "::") else host
    try:  # the address line inside: a Ctrl-C right after it still stops cleanly
        print(f"editor running at http://{shown}:{editor.server.get_port()}  (Save writes {out}; Ctrl-C stops)", flush=True)
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        print("editor stopped", flush=True)
    finally:
        editor.close()
