"""The SQEM edge-collapse loop (numba) and the replay of its history down to any sphere count.

Nodes are numbered like a merge tree: the input vertices are ``0..V-1`` and collapse ``k``
creates node ``V + k`` from its two children. Because a merged node always gets a fresh id, a
queue entry is stale exactly when one of its ends is no longer alive: lazy invalidation needs no
version counters and no decrease-key. Faces are rewired to the new node; a face whose corners
merge keeps living as a sphere-edge ``(a, b, b)`` and dies when it shrinks to one node; faces
that become identical are deduplicated. "Virtual" faces are 2-node links between disconnected
components (so a multi-part mesh still reaches a small sphere count); they guide collapses but
never appear in the output.

The history (children, sphere and cost of every collapse) is all that :func:`replay` needs to read
off the sphere-mesh at any count, so the mesh is decimated once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from shapehandles.data.spheremesh.sqem import NO_BOUND, minimise_into


@dataclass
class History:
    """A full decimation run: ``V`` input vertices, then one row per collapse."""

    num_vertices: int
    positions: np.ndarray  # (V, 3) input vertex positions (initial spheres, radius 0)
    faces: np.ndarray  # (F, 3) input faces plus virtual links (a, b, b)
    virtual: np.ndarray  # (F,) bool
    children: np.ndarray  # (K, 2) the two nodes each collapse merged
    spheres: np.ndarray  # (K, 4) the sphere of node V + k
    costs: np.ndarray  # (K,) SQEM cost of each collapse
    stages: np.ndarray  # (4,) how often each minimiser stage was used

    def node_spheres(self) -> np.ndarray:
        """Spheres of every node ever created, ``(V + K, 4)``."""
        init = np.concatenate([self.positions, np.zeros((self.num_vertices, 1))], axis=1)
        return np.concatenate([init, self.spheres])


@njit(cache=True, inline="always")
def _bound(mode: int, u: int, v: int, tau: np.ndarray, wlo: np.ndarray, whi: np.ndarray) -> float:
    """``R_max`` of the merge of ``u`` and ``v``; ``thickness`` falls back to ``width`` where no ray hit."""
    r = NO_BOUND
    if mode == 2 or mode == 3:
        r = min(tau[u], tau[v])
    if mode == 1 or mode == 3 or (mode == 2 and not np.isfinite(r)):
        for d in range(wlo.shape[1]):
            w = max(whi[u, d], whi[v, d]) - min(wlo[u, d], wlo[v, d])
            r = min(r, w)
    return max(min(r, NO_BOUND), 0.0)


@njit(cache=True, inline="always")
def _heap_push(heap: np.ndarray, key: np.ndarray, size: int, item: int, k: float) -> int:
    """Binary min-heap of ``item`` ids with their costs ``key`` kept beside them (no indirection)."""
    i = size
    while i > 0:
        p = (i - 1) >> 1
        if key[p] <= k:
            break
        heap[i] = heap[p]
        key[i] = key[p]
        i = p
    heap[i] = item
    key[i] = k
    return size + 1


@njit(cache=True, inline="always")
def _heap_pop(heap: np.ndarray, key: np.ndarray, size: int) -> tuple[int, int]:
    top = heap[0]
    size -= 1
    x = heap[size]
    kx = key[size]
    i = 0
    while True:
        left = 2 * i + 1
        if left >= size:
            break
        m = left
        if left + 1 < size and key[left + 1] < key[left]:
            m = left + 1
        if kx <= key[m]:
            break
        heap[i] = heap[m]
        key[i] = key[m]
        i = m
    heap[i] = x
    key[i] = kx
    return top, size


@njit(cache=True, inline="always")
def _grow(a: np.ndarray, need: int) -> np.ndarray:
    if need <= a.shape[0]:
        return a
    cap = max(need, 2 * a.shape[0])
    out = np.empty((cap,) + a.shape[1:], a.dtype)
    out[: a.shape[0]] = a
    return out


@njit(cache=True, inline="always")
def _evaluate_pair(u, v, A, b, c, sph, Q, q, out, pa, pb, L, cand, rhs, bound, reg):
    """Cost and sphere of collapsing ``u`` and ``v``: the SQEM optimum plus the balance term.

    ``Q, q, pa, pb, L, cand, rhs`` are the caller's scratch arrays: the ends' spheres are copied
    rather than passed as views of ``sph`` (see :func:`~.sqem.minimise_into`)."""
    for i in range(4):
        q[i] = b[u, i] + b[v, i]
        pa[i] = sph[u, i]
        pb[i] = sph[v, i]
        for j in range(4):
            Q[i, j] = A[u, i, j] + A[v, i, j]
    cost, stage = minimise_into(Q, q, c[u] + c[v], pa, pb, bound, out, L, cand, rhs)
    d2 = 0.0
    for i in range(3):
        d2 += (pa[i] - pb[i]) ** 2
    return cost + reg * Q[3, 3] * d2, stage


@njit(cache=True, inline="always")
def _small_argsort(keys: np.ndarray, m: int, order: np.ndarray) -> np.ndarray:
    """Argsort of ``keys[:m]`` into ``order[:m]`` (a reused buffer): insertion sort for the short
    lists of one collapse, else quicksort."""
    if m > 32:
        return np.argsort(keys[:m])
    for j in range(m):
        order[j] = j
    for j in range(1, m):
        x = order[j]
        kx = keys[x]
        i = j - 1
        while i >= 0 and keys[order[i]] > kx:
            order[i + 1] = order[i]
            i -= 1
        order[i + 1] = x
    return order


@njit(cache=True, nogil=True)
def collapse_loop(
    pos: np.ndarray,
    faces_in: np.ndarray,
    virtual: np.ndarray,
    edges: np.ndarray,
    A0: np.ndarray,
    b0: np.ndarray,
    c0: np.ndarray,
    tau0: np.ndarray,
    wlo0: np.ndarray,
    whi0: np.ndarray,
    mode: int,
    stop_count: int,
    reg: float,
):
    """Greedy SQEM edge collapses until ``stop_count`` nodes remain or no edge is left.

    Returns ``children (K, 2)``, ``spheres (K, 4)``, ``costs (K,)``, ``stages (4,)``.
    """
    nv = pos.shape[0]
    nn = 2 * nv
    nf = faces_in.shape[0]
    A = np.zeros((nn, 4, 4))
    b = np.zeros((nn, 4))
    c = np.zeros(nn)
    sph = np.zeros((nn, 4))
    A[:nv] = A0
    b[:nv] = b0
    c[:nv] = c0
    sph[:nv, :3] = pos
    nd = wlo0.shape[1]
    tau = np.full(nn, np.inf)
    tau[:nv] = tau0
    wlo = np.zeros((nn, nd))
    whi = np.zeros((nn, nd))
    wlo[:nv] = wlo0
    whi[:nv] = whi0
    alive = np.zeros(nn, np.bool_)
    alive[:nv] = True
    fv = faces_in.copy()
    fdead = np.zeros(nf, np.bool_)

    # incidence lists: node -> faces, stored in one growing pool
    deg = np.zeros(nv + 1, np.int64)
    for f in range(nf):
        for k in range(3):
            if k == 0 or fv[f, k] != fv[f, k - 1]:
                deg[fv[f, k] + 1] += 1
    starts = np.cumsum(deg)
    pool = np.empty(max(4 * nf, 16), np.int64)
    lst_start = np.zeros(nn, np.int64)
    lst_len = np.zeros(nn, np.int64)
    lst_start[:nv] = starts[:nv]
    for f in range(nf):
        for k in range(3):
            if k == 0 or fv[f, k] != fv[f, k - 1]:
                v = fv[f, k]
                pool[lst_start[v] + lst_len[v]] = f
                lst_len[v] += 1
    pool_used = starts[nv]

    # candidate edges and the heap over them; ``pu, pv`` hold the pairs still to be evaluated
    # (first the input edges, then after each collapse the new node's edges), pushed in one place
    cap = max(2 * edges.shape[0] + 16 * nv, 16)
    cu = np.empty(cap, np.int64)
    cv = np.empty(cap, np.int64)
    cs = np.empty((cap, 4))
    ccost = np.empty(cap)
    heap = np.empty(cap, np.int64)
    hkey = np.empty(cap)
    ncand = 0
    hsize = 0
    stages = np.zeros(4, np.int64)
    Q = np.empty((4, 4))
    q = np.empty(4)
    out = np.empty(4)
    pa = np.empty(4)
    pb = np.empty(4)
    L = np.zeros((4, 4))
    cand = np.empty(4)
    rhs = np.empty(4)
    pu = edges[:, 0].copy()
    pv = edges[:, 1].copy()
    npend = edges.shape[0]

    children = np.empty((nv, 2), np.int64)
    spheres = np.empty((nv, 4))
    costs = np.empty(nv)
    stamp = np.full(nn, -1, np.int64)
    nalive = nv
    k = 0
    tmp = np.empty(64, np.int64)
    keys = np.empty(64, np.int64)
    order_buf = np.empty(64, np.int64)
    while True:
        need = ncand + npend
        if need > cu.shape[0]:
            cu = _grow(cu, need)
            cv = _grow(cv, need)
            cs = _grow(cs, need)
            ccost = _grow(ccost, need)
            heap = _grow(heap, need)
            hkey = _grow(hkey, need)
        for e in range(npend):
            u, v = pu[e], pv[e]
            cost, st = _evaluate_pair(u, v, A, b, c, sph, Q, q, out, pa, pb, L, cand, rhs, _bound(mode, u, v, tau, wlo, whi), reg)
            stages[st] += 1
            cu[ncand], cv[ncand], ccost[ncand] = u, v, cost
            for i in range(4):
                cs[ncand, i] = out[i]
            hsize = _heap_push(heap, hkey, hsize, ncand, cost)
            ncand += 1
        npend = 0
        if nalive <= stop_count or hsize == 0:
            break
        item, hsize = _heap_pop(heap, hkey, hsize)
        u, v = cu[item], cv[item]
        if not (alive[u] and alive[v]):
            continue
        w = nv + k
        alive[u] = False
        alive[v] = False
        alive[w] = True
        for i in range(4):
            b[w, i] = b[u, i] + b[v, i]
            sph[w, i] = cs[item, i]
            for j in range(4):
                A[w, i, j] = A[u, i, j] + A[v, i, j]
        c[w] = c[u] + c[v]
        tau[w] = min(tau[u], tau[v])
        for d in range(nd):
            wlo[w, d] = min(wlo[u, d], wlo[v, d])
            whi[w, d] = max(whi[u, d], whi[v, d])
        children[k, 0], children[k, 1] = u, v
        for i in range(4):
            spheres[k, i] = cs[item, i]
        costs[k] = ccost[item]
        k += 1
        nalive -= 1

        # rewire the faces of u and v to w; gather the survivors with their keys
        total = lst_len[u] + lst_len[v]
        tmp = _grow(tmp, total)
        keys = _grow(keys, total)
        order_buf = _grow(order_buf, total)
        m = 0
        for side in range(2):
            x = u if side == 0 else v
            for j in range(lst_start[x], lst_start[x] + lst_len[x]):
                f = pool[j]
                if fdead[f]:
                    continue
                for t in range(3):
                    if fv[f, t] == u or fv[f, t] == v:
                        fv[f, t] = w
                a0, a1, a2 = fv[f, 0], fv[f, 1], fv[f, 2]
                if a0 == a1 and a1 == a2:
                    fdead[f] = True
                    continue
                lo_ = min(a0, min(a1, a2))
                hi_ = max(a0, max(a1, a2))
                mid = a0 + a1 + a2 - lo_ - hi_
                if mid == lo_:  # an edge face: one key for (a, a, b) and (a, b, b)
                    mid = hi_
                key = ((lo_ * nn + mid) * nn + hi_) * 2 + (1 if virtual[f] else 0)
                tmp[m] = f
                keys[m] = key
                m += 1
        order = _small_argsort(keys, m, order_buf)
        pool = _grow(pool, pool_used + m)
        lst_start[w] = pool_used
        n_kept = 0
        prev_key = -1
        prev_f = -1
        for j in range(m):
            f = tmp[order[j]]
            key = keys[order[j]] >> 1
            if key == prev_key:
                if f != prev_f:
                    fdead[f] = True  # an identical face already survives (real before virtual)
                continue
            prev_key = key
            prev_f = f
            pool[pool_used + n_kept] = f
            n_kept += 1
        lst_len[w] = n_kept
        pool_used += n_kept

        # the pairs of w with each distinct live neighbour, evaluated at the loop's top
        pu = _grow(pu, 3 * n_kept)
        pv = _grow(pv, 3 * n_kept)
        for j in range(lst_start[w], lst_start[w] + n_kept):
            f = pool[j]
            for t in range(3):
                x = fv[f, t]
                if x == w or stamp[x] == w or not alive[x]:
                    continue
                stamp[x] = w
                pu[npend], pv[npend] = w, x
                npend += 1
    return children[:k].copy(), spheres[:k].copy(), costs[:k].copy(), stages


@njit(cache=True)
def _representatives(children: np.ndarray, nv: int, k0: int) -> np.ndarray:
    """The node each input vertex belongs to after the first ``k0`` collapses (union-find)."""
    cur = np.arange(nv + k0)
    for j in range(k0):
        cur[children[j, 0]] = nv + j
        cur[children[j, 1]] = nv + j
    out = np.empty(nv, np.int64)
    for i in range(nv):
        root = i
        while cur[root] != root:
            root = cur[root]
        x = i
        while cur[x] != root:
            nxt = cur[x]
            cur[x] = root
            x = nxt
        out[i] = root
    return out


def _unique_faces(fv: np.ndarray, virtual: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Drop faces collapsed to a point and duplicates (a real face wins over a virtual one)."""
    s = np.sort(fv, axis=1)
    s[:, 1] = np.where(s[:, 1] == s[:, 0], s[:, 2], s[:, 1])  # edge faces as (a, b, b)
    keep = ~((s[:, 0] == s[:, 1]) & (s[:, 1] == s[:, 2]))
    s, virt = s[keep], virtual[keep]
    order = np.lexsort((virt, s[:, 2], s[:, 1], s[:, 0]))
    s, virt = s[order], virt[order]
    first = np.ones(len(s), bool)
    first[1:] = (s[1:] != s[:-1]).any(axis=1)
    return s[first], virt[first]


class Replay:
    """Sphere-mesh states read off a :class:`History`, for counts from ``high`` down to ``low``."""

    def __init__(self, hist: History, low: int, high: int):
        nv = hist.num_vertices
        k_total = len(hist.children)
        self.nodes = hist.node_spheres()
        self.min_count = nv - k_total  # what the run reached
        high = max(min(high, nv), self.min_count)
        low = max(min(low, high), self.min_count)
        k0 = nv - high
        rep = _representatives(hist.children, nv, k0)
        fv, virt = _unique_faces(rep[hist.faces], hist.virtual)
        alive = np.ones(nv + k_total, bool)
        alive[nv + k0 :] = False
        merged = hist.children[:k0].reshape(-1)
        alive[merged] = False
        self.states: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        count = high
        k = k0
        while True:
            self.states[count] = (np.flatnonzero(alive), fv, virt)
            if count <= low:
                break
            a, bb = hist.children[k]
            w = nv + k
            fv = np.where((fv == a) | (fv == bb), w, fv)
            fv, virt = _unique_faces(fv, virt)
            alive[a] = alive[bb] = False
            alive[w] = True
            k += 1
            count -= 1
        self.low, self.high = low, high

    def counts(self) -> list[int]:
        return sorted(self.states)

    def state(self, count: int) -> tuple[np.ndarray, np.ndarray]:
        """``spheres (n, 4)`` and ``triangles (m, 3)`` at ``count`` spheres, local indices.

        Rows of ``triangles``: sphere-triangles ``(i, j, k)``, then sphere-edges ``(i, j, j)`` that
        are no side of a triangle, then isolated spheres ``(i, i, i)``.
        """
        nodes, fv, virt = self.states[count]
        local = np.full(len(self.nodes), -1, np.int64)
        local[nodes] = np.arange(len(nodes))
        real = local[fv[~virt]]
        tri_mask = (real[:, 0] != real[:, 1]) & (real[:, 1] != real[:, 2])
        tris = real[tri_mask]
        e = real[~tri_mask][:, :2]  # edge faces are stored (a, b, b) with a < b
        if len(tris):
            sides = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [0, 2]]])
            n = len(nodes)
            covered = np.isin(e[:, 0] * n + e[:, 1], sides[:, 0] * n + sides[:, 1])
            e = e[~covered]
        used = np.zeros(len(nodes), bool)
        used[tris.reshape(-1)] = True
        used[e.reshape(-1)] = True
        iso = np.flatnonzero(~used)
        rows = np.concatenate(
            [tris.reshape(-1, 3), np.stack([e[:, 0], e[:, 1], e[:, 1]], axis=1), np.repeat(iso[:, None], 3, axis=1)]
        ).astype(np.int64)
        return self.nodes[nodes].copy(), rows
