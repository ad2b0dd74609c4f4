"""Ship a trained parser with the package: weights (no optimizer state) and a model card skeleton.

    .venv/bin/python scripts/ship_model.py RUN_OR_CKPT --name chair-cuboid --category chair [--card-notes FILE]

writes ``src/shapehandles/pretrained/<name>/`` (or ``$SHAPEHANDLES_MODELS/<name>/``); fill in the
card's measured numbers and licence, then ``shapehandles models`` lists it. Bad input: one line, exit 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("source", type=Path, help="a finished parser run folder or its checkpoint.safetensors")
    parser.add_argument("--name", required=True, help="the model's folder name, e.g. chair-cuboid")
    parser.add_argument("--category", required=True, help="what it parses: parse --category's value, e.g. chair")
    parser.add_argument("--card-notes", type=Path, help="Markdown appended to the model card")
    parser.add_argument("--dtype", default="fp16", choices=("fp16", "fp32"), help="how the weights are stored")
    parser.add_argument("--overwrite", action="store_true", help="replace a shipped model of the same name")
    parser.add_argument("--front", default="z", choices=("z", "x", "-z", "-x"),
                        help="the way its upright training shapes faced (COSEG chairs: x); parse --front auto turns inputs so")
    args = parser.parse_args(argv)

    from shapehandles.errors import ShapeHandlesError
    from shapehandles.pretrained.ship import ship

    try:
        notes = args.card_notes.read_text(encoding="utf-8") if args.card_notes else ""
        model = ship(args.source, args.name, args.category, notes, args.dtype, overwrite=args.overwrite, front=args.front)
    except (ShapeHandlesError, OSError) as e:
        print(f"ship_model: error: {' '.join(str(e).split())}", file=sys.stderr)
        raise SystemExit(2) from None
    print(f"{model.folder}: {model.label()}, {model.size_bytes / 1e6:.1f} MB; fill in its {model.folder.name}/MODEL_CARD.md")


if __name__ == "__main__":
    main()
