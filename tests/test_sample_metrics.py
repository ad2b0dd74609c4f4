"""The sample-quality metrics against looped brute-force definitions, and their properties."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shapehandles.eval import sample_metrics as sm


def brute_cd(x: np.ndarray, y: np.ndarray) -> float:
    """PointFlow's squared Chamfer distance, one point at a time (inf when a cloud is empty)."""
    if len(x) == 0 or len(y) == 0:
        return math.inf
    there = np.mean([min(float(((p - q) ** 2).sum()) for q in y) for p in x])
    back = np.mean([min(float(((p - q) ** 2).sum()) for q in x) for p in y])
    return float(there + back)


def brute_metrics(samples: list[np.ndarray], refs: list[np.ndarray]) -> dict[str, float]:
    """MMD, COV and 1-NNA from their definitions, looped, with the documented tie rules."""
    cd = {(i, j): brute_cd(a, b) for i, a in enumerate(samples + refs) for j, b in enumerate(samples + refs)}
    S, R = range(len(samples)), range(len(samples), len(samples) + len(refs))
    mmd = np.mean([min(cd[r, s] for s in S) for r in R])
    covered = set()
    for s in S:
        best = min(cd[s, r] for r in R)
        if math.isfinite(best):
            covered |= {r for r in R if cd[s, r] == best}
    scores = []
    for i in [*S, *R]:
        others = [j for j in [*S, *R] if j != i]
        best = min(cd[i, j] for j in others)
        if not math.isfinite(best):
            scores.append(1.0)
            continue
        tied = [j for j in others if cd[i, j] == best]
        scores.append(sum((j in S) == (i in S) for j in tied) / len(tied))
    return {"mmd_cd": float(mmd), "cov_cd": len(covered) / len(refs), "nna_cd": float(np.mean(scores))}


def fast_metrics(samples: list[np.ndarray], refs: list[np.ndarray]) -> dict[str, float]:
    d = sm.chamfer_matrix(samples + refs)
    s = len(samples)
    return sm.sample_scores(d[:s, :s], d[s:, s:], d[:s, s:])


def clouds(min_sets: int = 1, max_sets: int = 5, empty: bool = False):
    """Lists of small random clouds (1-12 points each; optionally some empty), float32-exact."""
    low = 0 if empty else 1

    def make(seed_sizes):
        seed, sizes = seed_sizes
        rng = np.random.default_rng(seed)
        return [rng.uniform(-1, 1, (k, 3)).astype(np.float32).astype(np.float64) for k in sizes]

    sizes = st.lists(st.integers(low, 12), min_size=min_sets, max_size=max_sets)
    return st.tuples(st.integers(0, 2**32 - 1), sizes).map(make)


@settings(max_examples=40, deadline=None)
@given(clouds(), clouds(empty=True))
def test_chamfer_matrix_matches_the_looped_definition(a, b):
    fast = sm.chamfer_matrix(a, b)
    brute = np.array([[brute_cd(x, y) for y in b] for x in a])
    assert fast.shape == (len(a), len(b))
    assert np.array_equal(np.isinf(fast), np.isinf(brute))
    fin = np.isfinite(brute)
    np.testing.assert_allclose(fast[fin], brute[fin], rtol=1e-5, atol=1e-7)


@settings(max_examples=30, deadline=None)
@given(clouds(max_sets=6, empty=True))
def test_the_symmetric_matrix_is_the_rectangular_one_exactly_symmetric(a):
    sym, rect = sm.chamfer_matrix(a), sm.chamfer_matrix(a, a)
    assert np.array_equal(sym, sym.T)
    np.testing.assert_array_equal(sym, rect)  # CD(x, x) = 0 exactly, inf for an empty cloud
    assert np.array_equal(rect, rect.T)  # CD(x, y) and CD(y, x) are the same sums


@settings(max_examples=40, deadline=None)
@given(clouds(max_sets=4, empty=True), clouds(min_sets=2, max_sets=4))
def test_metrics_match_their_looped_definitions(samples, refs):
    fast, brute = fast_metrics(samples, refs), brute_metrics(samples, refs)
    for k in ("cov_cd", "nna_cd"):
        assert fast[k] == pytest.approx(brute[k], abs=1e-12), k
    if math.isfinite(brute["mmd_cd"]):
        assert fast["mmd_cd"] == pytest.approx(brute["mmd_cd"], rel=1e-5)
    else:
        assert fast["mmd_cd"] == math.inf  # every sample empty


def test_ties_between_duplicates_follow_the_documented_rules(rng):
    """Duplicate clouds tie exactly: COV counts every tied reference, 1-NNA splits a tie."""
    x, y = rng.uniform(-1, 1, (20, 3)), rng.uniform(-1, 1, (20, 3))
    m = fast_metrics([x], [x, x, y])  # the sample ties with two references
    assert m["cov_cd"] == pytest.approx(2 / 3)
    # the sample: two tied references (0 correct); each copy: the sample and the other copy tie
    # (1/2); y: the three copies of x tie, one of them a sample (2/3)
    assert m["nna_cd"] == pytest.approx((0 + 0.5 + 0.5 + 2 / 3) / 4)
    brute = brute_metrics([x], [x, x, y])
    assert (m["cov_cd"], m["nna_cd"]) == (brute["cov_cd"], brute["nna_cd"])


@settings(max_examples=20, deadline=None)
@given(clouds(min_sets=2, max_sets=6), st.randoms(use_true_random=False))
def test_the_same_set_on_both_sides(refs, rnd):
    """MMD(R, R) = 0, COV(R, R) = 1, and 1-NNA between two copies of distinct clouds is 0: every
    cloud's nearest neighbour is its copy, of the other label."""
    copies = [c.copy() for c in refs]
    rnd.shuffle(copies)
    m = fast_metrics(copies, refs)
    assert m["mmd_cd"] == 0.0 and m["cov_cd"] == 1.0
    assert m["nna_cd"] == 0.0


@settings(max_examples=20, deadline=None)
@given(clouds(max_sets=5, empty=True), clouds(min_sets=2, max_sets=5), st.randoms(use_true_random=False))
def test_metrics_do_not_depend_on_the_order_of_the_sets(samples, refs, rnd):
    a = fast_metrics(samples, refs)
    rnd.shuffle(samples)
    rnd.shuffle(refs)
    b = fast_metrics(samples, refs)
    assert a["cov_cd"] == b["cov_cd"] and a["nna_cd"] == b["nna_cd"]
    assert a["mmd_cd"] == pytest.approx(b["mmd_cd"], rel=1e-12)


def test_well_separated_sets_are_told_apart(rng):
    refs = [rng.uniform(-1, 1, (64, 3)) for _ in range(6)]
    far = [rng.uniform(-1, 1, (64, 3)) + [10.0, 0, 0] for _ in range(6)]
    m = fast_metrics(far, refs)
    assert m["nna_cd"] == 1.0
    assert m["mmd_cd"] >= 2 * 8.0**2  # the gap between the cubes is 8, squared, both ways


def test_an_empty_sample_is_the_worst_sample(rng):
    """A sample without a surface never helps: MMD and COV are those of the other samples, and in
    1-NNA it is told apart (the others and the references are scored as without it)."""
    samples = [rng.uniform(-1, 1, (32, 3)) for _ in range(3)]
    refs = [rng.uniform(-1, 1, (32, 3)) for _ in range(4)]
    with_empty = fast_metrics(samples + [np.zeros((0, 3))], refs)
    without = fast_metrics(samples, refs)
    assert with_empty["mmd_cd"] == without["mmd_cd"] and with_empty["cov_cd"] == without["cov_cd"]
    assert with_empty["nna_cd"] == pytest.approx((without["nna_cd"] * 7 + 1) / 8)
    all_empty = fast_metrics([np.zeros((0, 3))] * 2, refs)
    assert all_empty == {"mmd_cd": math.inf, "cov_cd": 0.0, "nna_cd": 1.0}


def test_spectrum_summary_of_known_covariances():
    iso = sm.spectrum_summary(sm.spectrum(np.eye(20)))
    assert iso == {"trace_per_dim": 1.0, "median": 1.0, "dims_90": 18, "dims_99": 20, "effective_rank": pytest.approx(20)}
    ev = sm.spectrum(np.diag([0.0, 3.0, 3.0, 3.0, 1e-3]))
    np.testing.assert_allclose(ev, [3, 3, 3, 1e-3, 0])
    s = sm.spectrum_summary(ev)
    assert (s["dims_90"], s["dims_99"], s["median"]) == (3, 3, 3.0)
    assert s["effective_rank"] == pytest.approx(3.0, abs=0.01)
    assert sm.spectrum_summary(np.zeros(4))["effective_rank"] == 0.0


def test_code_spectrum_recovers_a_sliver(rng):
    """Codes that fill 3 of 16 dimensions: 3 eigenvalues near their variances, the rest near 0."""
    basis = np.linalg.qr(rng.normal(size=(16, 16)))[0][:, :3]
    codes = rng.normal(size=(4000, 3)) * [2.0, 1.0, 0.5] @ basis.T + 0.3
    ev = sm.code_spectrum(codes)
    assert np.all(np.diff(ev) <= 0)
    np.testing.assert_allclose(ev[:3], [4.0, 1.0, 0.25], rtol=0.08)
    assert ev[3] < 1e-12
    assert sm.spectrum_summary(ev)["dims_99"] == 3


def test_chamfer_matrix_gives_torch_its_thread_count_back():
    """numba's OpenMP layer starts the OpenMP runtime torch shares; left alone, torch then ran on every
    core (one thread was set) and training after evaluate-samples in one process was 2-8x slower."""
    import subprocess
    import sys

    code = ("import numpy as np, torch; torch.set_num_threads(1); from shapehandles.eval import sample_metrics as sm; "
            "sm.chamfer_matrix([np.random.default_rng(0).normal(size=(64, 3)) for _ in range(6)]); "
            "print(torch.get_num_threads())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "1"
