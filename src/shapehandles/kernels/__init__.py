"""Geometry kernels: pure tensor functions (no ``torch.nn``, no I/O), batched over leading dims.

Importing them does not import torch. The rotation, the cuboid corners, every type's
``inside`` test and ``from_raw`` are written against :mod:`shapehandles.kernels.xp` and also run
on numpy arrays (meshes, ``info``'s volume, parsing without torch); the rest needs tensors.

Shapes follow one convention: ``points`` is ``(..., P, 3)`` and ``params`` is ``(..., D)``;
leading dimensions broadcast, and a distance field comes back as ``(..., P)``.
"""
