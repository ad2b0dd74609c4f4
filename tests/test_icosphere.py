"""The in-house icosphere is trimesh's, bit for bit: sphere-triangle meshes and their seeded samples
did not change when trimesh left ``parse --refine``'s imports."""

from __future__ import annotations

import numpy as np
import pytest

from shapehandles.icosphere import icosphere


@pytest.mark.parametrize("subdivisions", [0, 1, 2, 3])
def test_equals_trimesh(subdivisions):
    import trimesh

    ref = trimesh.creation.icosphere(subdivisions=subdivisions)
    v, f = icosphere(subdivisions)
    assert np.array_equal(v, ref.vertices) and np.array_equal(f, ref.faces)


def test_unit_closed_outward_and_read_only():
    v, f = icosphere(2)
    assert v.shape == (162, 3) and f.shape == (320, 3)
    assert np.allclose(np.linalg.norm(v, axis=1), 1.0)
    tri = v[f]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    assert (np.einsum("fd,fd->f", normals, tri.mean(axis=1)) > 0).all()  # every face faces out
    edges = np.sort(f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    assert (np.unique(edges, axis=0, return_counts=True)[1] == 2).all()  # closed: each edge in two faces
    with pytest.raises(ValueError):
        v[0, 0] = 2.0
