"""Large inputs: normal-aware vertex clustering down to a face budget, and chunked sampling.

The SQEM collapse loop costs time and memory in proportion to its input (a 3M-face mesh took
3 minutes and 6.5 GB), while a sphere-mesh of 10 to 40 spheres needs nowhere near that detail.
Inputs above :data:`FACE_BUDGET` faces are first clustered on a uniform grid (Rossignac &
Borrel 1993): every vertex joins the cluster of its grid cell, placed at the area-weighted mean
of its members, and faces whose corners fall into fewer than three clusters disappear. A few
passes over the faces, in chunks, with memory linear in the input.

Plain clustering welds the two sides of a wall thinner than a cell into one sheet, which would
leave the thickness radius bound nothing to measure. So a cell is split further by the dominant
axis and sign of each vertex's normal (6 buckets): the two sides of a wall face opposite ways
and never share a cluster. The cell size is estimated from the surface area and corrected from
the face count it gives.

The decimation runs on the clustered mesh; the Hausdorff distance is still measured against
samples of the original surface (:func:`sample_faces`).
"""

from __future__ import annotations

import numpy as np

FACE_BUDGET = 100_000  # inputs with more faces are clustered down to about half to all of this
CHUNK = 1 << 18  # faces per chunk of the per-face passes (bounds their temporaries)


def _cross(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    t = vertices[faces]
    return np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])


def _vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Area-weighted vertex normals (unnormalised, ``(V, 3)``) and vertex areas (a third of the
    incident face areas, ``(V,)``)."""
    nv = len(vertices)
    normal = np.zeros((nv, 3))
    area = np.zeros(nv)
    for s in range(0, len(faces), CHUNK):
        f = faces[s : s + CHUNK]
        cr = _cross(vertices, f)
        a = np.linalg.norm(cr, axis=1) / 6.0
        for k in range(3):
            area += np.bincount(f[:, k], a, minlength=nv)
            for d in range(3):
                normal[:, d] += np.bincount(f[:, k], cr[:, d], minlength=nv)
    return normal, area


def _cluster(vertices, faces, bucket, weight, lo, cell) -> tuple[np.ndarray, np.ndarray]:
    """Cluster by (grid cell, normal bucket): cluster positions and the faces that survive, once each."""
    ijk = np.floor((vertices - lo) / cell).astype(np.int64)
    dims = ijk.max(axis=0) + 1
    key = ((ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]) * 6 + bucket
    _, label = np.unique(key, return_inverse=True)
    n = int(label.max()) + 1
    w = np.bincount(label, weight, minlength=n)
    pos = np.stack([np.bincount(label, weight * vertices[:, d], minlength=n) for d in range(3)], axis=1) / w[:, None]
    f = label[faces]
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
    s = np.sort(f, axis=1)
    pair = s[:, 0] * n + s[:, 1]  # with s[:, 2] as a second key: no int64 overflow for any n
    order = np.lexsort((s[:, 2], pair))  # stable: the first face of each corner set comes first
    first = np.ones(len(order), bool)
    first[1:] = (pair[order[1:]] != pair[order[:-1]]) | (s[order[1:], 2] != s[order[:-1], 2])
    return pos, f[np.sort(order[first])]


def cluster_vertices(vertices: np.ndarray, faces: np.ndarray, budget: int = FACE_BUDGET) -> tuple[np.ndarray, np.ndarray]:
    """A coarser mesh approximating the input, aiming at ``0.5 * budget`` to ``budget`` faces
    (the cell size is corrected up to five times; the last pass is kept).

    Faces keep their orientation and file order; clusters no face uses may remain (the caller
    drops them).
    """
    normal, area = _vertex_normals(vertices, faces)
    axis = np.abs(normal).argmax(axis=1)
    bucket = 2 * axis + (normal[np.arange(len(normal)), axis] < 0)
    weight = area + 1e-300  # a vertex of degenerate faces only still gets a position
    lo = vertices.min(axis=0)
    finest = float((vertices.max(axis=0) - lo).max()) / 2**19  # keeps the cell keys inside int64
    # about 6.5 faces per h^2 of surface: 2 faces a cluster, ~1.5 cells crossed per h^2, and
    # the clusters that the normal buckets split (measured on a noisy 3M-face chair)
    cell = np.sqrt(6.5 * area.sum() / (0.75 * budget))
    for _ in range(5):
        cell = max(cell, finest)
        pos, f = _cluster(vertices, faces, bucket, weight, lo, cell)
        ratio = len(f) / budget
        if 0.5 <= ratio <= 1.0:
            break
        cell *= np.sqrt(max(ratio, 0.01) / 0.75)
    return pos, f


def sample_faces(vertices: np.ndarray, faces: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` area-weighted uniform samples ``(n, 3)`` on a large mesh, without ``(F, 3, 3)``
    temporaries (the same distribution as :func:`shapehandles.handles.sample_triangles`)."""
    area = np.concatenate([np.linalg.norm(_cross(vertices, faces[s : s + CHUNK]), axis=1) for s in range(0, len(faces), CHUNK)])
    cdf = np.cumsum(area)
    idx = np.minimum(np.searchsorted(cdf, rng.random(n) * cdf[-1], side="right"), len(faces) - 1)
    u, w = rng.random(n), rng.random(n)
    flip = u + w > 1
    u[flip], w[flip] = 1 - u[flip], 1 - w[flip]
    t = vertices[faces[idx]]
    return t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + w[:, None] * (t[:, 2] - t[:, 0])
