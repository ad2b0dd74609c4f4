"""Estimate a mesh's up axis and front (the shipped orientation estimators) and optionally write it turned +Y up."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import tyro

ROTATED_SUFFIXES = (".obj", ".off", ".ply")


def main(mesh: tyro.conf.Positional[Path], output: Annotated[Path | None, tyro.conf.arg(aliases=("-o",))] = None,
         front: bool = False) -> None:
    """Print one JSON line: "up" (the unit vector of MESH's coordinates that points up), "up_axis"
    (its --up name), "rotation" (3x3 row-major, MESH's coordinates to the canonical +Y-up ones),
    "confidence" (the chosen axis's probability) and "probabilities" (all six); "front" (the unit
    vector of MESH's coordinates that its front faces: a chair's open side, an animal's head, an
    airplane's nose; arbitrary for a table) and "front_confidence".

    Args:
        mesh: a triangle mesh (.obj, .off, .ply, .stl, .glb, .gltf) in any position, scale and axis orientation.
        output: also write MESH turned so that its up axis is +Y, about its bounding-box centre, at its own scale (.obj, .off or .ply).
        front: "rotation" (and --output) also turn the front to +Z.
    """
    import json

    from shapehandles import atomic
    from shapehandles.cli.guards import output_file
    from shapehandles.data.meshes import AUTO_POINTS, load_mesh, sample_surface
    from shapehandles.orient.estimator import estimate_up
    from shapehandles.orient.front import FRONTS, FRONT_NAMES, estimate_front
    from shapehandles.up_axis import UP_AXES

    if output is not None:
        output_file(output, ROTATED_SUFFIXES, inputs=(mesh,))
    m = load_mesh(mesh)
    points = sample_surface(m.vertices, m.faces, AUTO_POINTS)
    est = estimate_up(points)
    facing = estimate_front(points @ est.rotation.T)
    rotation = facing.turn @ est.rotation if front else est.rotation
    if output is not None:
        import trimesh

        v = m.frame.scale * (m.vertices @ rotation.T) + m.frame.center  # about the bounding-box centre
        data = trimesh.Trimesh(v, m.faces, process=False).export(file_type=output.suffix[1:].lower())
        atomic.write_bytes(output, data if isinstance(data, bytes) else data.encode("utf-8"))
    print(json.dumps({
        "mesh": str(mesh), "up": est.up_vector.tolist(), "up_axis": est.up, "rotation": rotation.tolist(),
        "confidence": round(est.confidence, 4),
        "probabilities": {a: round(float(p), 4) for a, p in zip(UP_AXES, est.probabilities)},
        "front": (est.rotation.T @ FRONTS[FRONT_NAMES.index(facing.front)]).tolist(),
        "front_confidence": round(facing.confidence, 4),
        **({"output": str(output)} if output is not None else {}),
    }))
