"""The labelled real meshes the estimator is trained and measured on, their held-out split and points.

Up axes come from ``labels.json`` (PSB and INFOMR, labelled by looking) and from the data sets'
own documentation (COSEG chairs +Y, TOSCA +Z). The split is seeded and made per source folder
(a PSB category, an INFOMR class, COSEG, TOSCA), so every category has held-out meshes from every
source; TOSCA is split by animal, as its meshes are poses of four animals.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

LABELS = Path(__file__).with_name("labels.json")
CATEGORY = {"psb/airplane": "airplane", "psb/chair": "chair", "psb/table": "table", "psb/fourleg": "animal",
            "infomr/Jet": "airplane", "infomr/Biplane": "airplane", "infomr/Monoplane": "airplane",
            "infomr/NonWheelChair": "chair", "infomr/RectangleTable": "table", "infomr/RoundTable": "table",
            "infomr/Quadruped": "animal", "coseg_chairs": "chair", "tosca": "animal"}
SUFFIX = {"psb": "off", "infomr": "obj"}


@dataclass(frozen=True)
class LabelledMesh:
    key: str  # <folder>/<stem>, a key of labels.json or coseg_chairs/<id>, tosca/<name>
    path: Path
    up: str  # the file's up axis (shapehandles.up_axis)
    folder: str  # the source folder the split is made in
    group: str  # meshes of one group are held out together

    @property
    def category(self) -> str:
        return CATEGORY[self.folder]


def labelled_meshes(root: Path) -> list[LabelledMesh]:
    """Every labelled mesh under ``root`` whose file exists."""
    out = []
    for key, up in json.loads(LABELS.read_text())["labels"].items():
        source, cls, stem = key.split("/")
        path = root / source / cls / ("off" if source == "psb" else "") / f"{stem}.{SUFFIX[source]}"
        out.append(LabelledMesh(key, path, up, f"{source}/{cls}", key))
    for p in sorted((root / "coseg_chairs" / "meshes").glob("*.obj")):
        out.append(LabelledMesh(f"coseg_chairs/{p.stem}", p, "y", "coseg_chairs", p.stem))
    for p in sorted((root / "tosca").glob("*.off")):
        out.append(LabelledMesh(f"tosca/{p.stem}", p, "z", "tosca", re.sub(r"\d+$", "", p.stem)))
    return [m for m in out if m.path.is_file()]


def split(meshes: list[LabelledMesh], held_out: float = 0.3, seed: int = 0) -> tuple[list[LabelledMesh], list[LabelledMesh]]:
    """``(train, test)``: in each source folder, a seeded ``held_out`` share of its groups (at least one) is test."""
    rng = np.random.default_rng(seed)
    test_groups: set[str] = set()
    for folder in sorted({m.folder for m in meshes}):
        groups = sorted({m.group for m in meshes if m.folder == folder})
        k = max(1, round(held_out * len(groups)))
        test_groups |= {groups[i] for i in rng.permutation(len(groups))[:k]}
    return [m for m in meshes if m.group not in test_groups], [m for m in meshes if m.group in test_groups]


def canonical_points(mesh: LabelledMesh, n: int = 4096, cache: Path | None = None) -> np.ndarray:
    """``(n, 3)`` float32 surface samples of ``mesh`` in the canonical +Y-up frame (its label applied)."""
    from shapehandles.data.meshes import load_mesh, sample_surface

    # the label is in the name: points cached under a corrected label are not reused
    cached = cache / f"{mesh.key.replace('/', '__')}_{mesh.up.replace('-', 'neg')}_{n}.npy" if cache else None
    if cached is not None and cached.is_file():
        return np.load(cached)
    m = load_mesh(mesh.path, mesh.up)
    points = sample_surface(m.vertices, m.faces, n, seed=0)
    if cached is not None:
        cached.parent.mkdir(parents=True, exist_ok=True)
        np.save(cached, points)
    return points
