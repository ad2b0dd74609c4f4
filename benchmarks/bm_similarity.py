"""Similarity + set losses, forward and backward: fused kernels vs the tensor path vs a naive loop.

Batch 32, 30 generated x 30 target handles, 64 probes (the paper's sizes). The loss is
``L_rec = P + C`` (eq. 3-5) from handle parameters (leaves with gradients) and existence
probabilities; the network's output map is not timed. Three implementations, timed in the
same run: the fused CPU kernels (:mod:`shapehandles.fused_losses`, training's `--fused-loss`), the
tensor path they are checked against (:func:`shapehandles.losses.pairwise` + ``reconstruction``),
and the paper's equations as Python loops. The ratios are what to read on a noisy machine.
Target: <= 1 ms per batch on a 2-core CPU.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bm_similarity.py [--repeats 200]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import torch

from shapehandles import losses
from shapehandles.handles import CUBOID, SPHERE_TRIANGLE
from shapehandles.kernels.similarity import probe_grid, similarity


def fused_step(ht, pred, e, target, probes):
    pred.grad = e.grad = None
    p, c = losses.reconstruction_terms(pred, e, target, ht, probes)
    loss = p + c
    loss.backward()
    return loss


def tensor_step(ht, pred, e, target, probes):
    pred.grad = e.grad = None
    loss = losses.reconstruction(losses.pairwise(pred, target, ht, probes), e)
    loss.backward()
    return loss


def naive_step(ht, pred, e, target, probes):
    """The paper's equations written as loops over the batch, targets and handles."""
    pred.grad = e.grad = None
    B, K, _ = pred.shape
    total = 0.0
    for b in range(B):
        D = [[similarity(pred[b, i], target[b, j], probes[None], ht.distance).reshape(()) for j in range(target.shape[1])]
             for i in range(K)]
        for i in range(K):  # precision
            total = total + e[b, i] * torch.stack(D[i]).min()
        for j in range(target.shape[1]):  # coverage
            col = torch.stack([D[i][j] for i in range(K)])
            order = torch.argsort(col.detach())
            keep = 1.0
            for i in order.tolist():
                total = total + col[i] * e[b, i] * keep
                keep = keep * (1 - e[b, i])
    loss = total / B
    loss.backward()
    return loss


def timeit(fn, repeats):
    """Median wall seconds and median process CPU seconds of ``fn`` (after a warm-up call)."""
    fn()  # warm-up (numba compile, allocator)
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return statistics.median(wall), statistics.median(cpu)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=200)
    ap.add_argument("--naive-repeats", type=int, default=1)
    ap.add_argument("--naive-batch", type=int, default=1, help="the looped path runs on this many shapes; "
                    "its time is scaled linearly to the full batch")
    args = ap.parse_args()
    B, K, M = 32, 30, 30
    probes = probe_grid()
    gen = torch.Generator().manual_seed(0)
    print(f"# similarity + L_rec forward/backward, B={B}, K={K}, M={M}, P={len(probes)}, "
          f"torch {torch.__version__}, {torch.get_num_threads()} threads, {platform.processor() or platform.machine()}")
    print(f"# load average at start: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print("| handle type | fused wall (ms) | fused CPU (ms) | tensor path wall (ms) | naive loop wall (ms, scaled) "
          "| fused vs tensor | fused vs naive | same loss |")
    print("|---|---|---|---|---|---|---|---|")
    for ht in (CUBOID, SPHERE_TRIANGLE):
        pred = ht.from_raw(torch.tanh(torch.randn(B, K, 12, generator=gen))).requires_grad_()
        e = torch.rand(B, K, generator=gen).requires_grad_()
        target = ht.from_raw(torch.tanh(torch.randn(B, M, 12, generator=gen)))
        fast, fast_cpu = timeit(lambda: fused_step(ht, pred, e, target, probes), args.repeats)
        ref = timeit(lambda: tensor_step(ht, pred, e, target, probes), args.repeats)[0]
        nb = args.naive_batch
        sub = (pred[:nb].detach().requires_grad_(), e[:nb].detach().requires_grad_(), target[:nb])
        slow = timeit(lambda: naive_step(ht, *sub, probes), args.naive_repeats)[0] * B / nb
        values = [step(ht, *sub, probes) for step in (fused_step, tensor_step, naive_step)]
        same = all(torch.allclose(v, values[-1], rtol=1e-4) for v in values)
        print(f"| {ht.name} | {fast * 1e3:.2f} | {fast_cpu * 1e3:.2f} | {ref * 1e3:.2f} | {slow * 1e3:.0f} "
              f"| {ref / fast:.1f}x | {slow / fast:.0f}x | {same} |")


if __name__ == "__main__":
    main()
