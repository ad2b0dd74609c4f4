"""The 24 proper axis-aligned rotations and the six up axes as unit vectors.

The estimator is made exactly equivariant under these rotations by averaging its answers over
them (:mod:`shapehandles.orient.estimator`), and training and the benchmark turn shapes by them.
"""

from __future__ import annotations

import itertools

import numpy as np

from shapehandles.up_axis import UP_AXES, UP_ROWS


def axis_rotations() -> np.ndarray:
    """The 24 signed permutation matrices with determinant +1, ``(24, 3, 3)`` float64, identity first."""
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            m = np.zeros((3, 3))
            m[range(3), perm] = signs
            if np.linalg.det(m) > 0:
                out.append(m)
    return np.stack(out)


def axis_angle(axis, degrees: float) -> np.ndarray:
    """The rotation by ``degrees`` about ``axis`` (any length), ``(3, 3)`` (Rodrigues)."""
    k = np.asarray(axis, dtype=np.float64)
    k = k / np.linalg.norm(k)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    a = np.radians(degrees)
    return np.eye(3) + np.sin(a) * kx + (1 - np.cos(a)) * kx @ kx


def up_vectors() -> np.ndarray:
    """``(6, 3)``: row ``k`` is the input-coordinates unit vector of ``UP_AXES[k]`` (``Q^T e_y``)."""
    return np.array([np.array(UP_ROWS[name], float)[1] for name in UP_AXES])


def axis_index(vectors: np.ndarray) -> np.ndarray:
    """The index in :data:`UP_AXES` of the axis nearest each unit vector ``(..., 3)``."""
    return np.argmax(np.asarray(vectors, float) @ up_vectors().T, axis=-1)
