"""Group a data set's meshes by their up-axis label, so that each group prepares with its own ``--up``.

The labels are this project's own (``orient/labels.json``, keyed ``infomr/<Class>/<stem>``).
Each mesh of ``ROOT/<Class>/`` is linked into ``OUT/up_<axis>/<Class>/`` (``up_auto`` for meshes
without a label), keeping the class folders, so record ids and splits stay those of a plain
``prepare folder --root ROOT``:

    .venv/bin/python scripts/link_by_up_label.py ../shared/data/infomr Jet Biplane Monoplane -o AIR
    for up in y z -z x auto; do shapehandles prepare folder --root AIR/up_$up --category-map infomr --up=$up ...; done
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("root", type=Path, help="the data set's folder of class folders (INFOMR)")
    ap.add_argument("classes", nargs="+", help="class folders to link, e.g. Jet Biplane Monoplane")
    ap.add_argument("-o", "--out", type=Path, required=True)
    ap.add_argument("--prefix", default="infomr", help="the labels' key prefix for this data set")
    args = ap.parse_args(argv)
    labels = json.loads((Path(__file__).resolve().parents[1] / "src/shapehandles/orient/labels.json").read_text())["labels"]
    counts: dict[str, int] = {}
    for cls in args.classes:
        folder = args.root / cls
        if not folder.is_dir():
            print(f"link_by_up_label: error: no class folder {folder}", file=sys.stderr)
            sys.exit(2)
        for mesh in sorted(p for p in folder.iterdir() if p.is_file()):
            up = labels.get(f"{args.prefix}/{cls}/{mesh.stem}", "auto")
            dest = args.out / f"up_{up}" / cls / mesh.name
            dest.parent.mkdir(parents=True, exist_ok=True)
            if not dest.exists():
                dest.symlink_to(mesh.resolve())
            counts[up] = counts.get(up, 0) + 1
    print(", ".join(f"up_{k}: {v}" for k, v in sorted(counts.items())))


if __name__ == "__main__":
    main()
