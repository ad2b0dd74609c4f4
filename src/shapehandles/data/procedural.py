"""Seeded procedural shapes with part labels: chairs, tables, airplanes, four-legged animals.

Each shape is a union of closed primitive meshes (boxes, cylinders, capsules, spheres,
cones), one per part, with a per-face part label, so the same pipeline as for real data
runs on it (segmentation -> PCA cuboids, mesh -> sphere-mesh, mesh -> point cloud). The
structure varies, not only the proportions: chairs have four legs, a pedestal with 4-5
spokes or side panels, a solid / slatted / railed back and optional arms; tables have
rectangular or round tops on four legs, a pedestal or trestles, with an optional shelf;
airplanes have swept or straight wings, 0, 2 or 4 engines (under the wings or on the rear
fuselage) and a conventional, T or twin-fin tail; animals have varied body, leg, neck and
tail proportions, with optional ears, horns and tail.
+Y is up, +Z is forward. The same ``(category, seed)`` always gives the same mesh.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shapehandles.errors import ShapeHandlesError

CATEGORIES = ("chair", "table", "airplane", "animal")
_SECTIONS = 12  # cylinder / capsule resolution: enough for the shape, few faces


@dataclass
class ProceduralShape:
    """A part-labelled triangle mesh; ``labels[i]`` indexes ``part_names`` for face ``i``."""

    category: str
    vertices: np.ndarray  # (V, 3) float64
    faces: np.ndarray  # (F, 3) int64
    labels: np.ndarray  # (F,) int64
    part_names: list[str]


class _Builder:
    """Collects primitive parts into one labelled mesh."""

    def __init__(self) -> None:
        self.meshes: list = []
        self.names: list[str] = []

    def add(self, name: str, mesh) -> None:
        self.meshes.append(mesh)
        self.names.append(name)

    def box(self, name: str, center, extents, rotation: np.ndarray | None = None) -> None:
        import trimesh

        T = np.eye(4)
        if rotation is not None:
            T[:3, :3] = rotation
        T[:3, 3] = center
        self.add(name, trimesh.creation.box(extents=np.asarray(extents, float), transform=T))

    def cylinder(self, name: str, p0, p1, radius: float) -> None:
        import trimesh

        self.add(name, trimesh.creation.cylinder(radius=radius, segment=np.array([p0, p1], float), sections=_SECTIONS))

    def capsule(self, name: str, p0, p1, radius: float) -> None:
        import trimesh

        p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
        d = p1 - p0
        T = trimesh.geometry.align_vectors([0.0, 0.0, 1.0], d / np.linalg.norm(d))
        T[:3, 3] = 0.5 * (p0 + p1)
        m = trimesh.creation.capsule(height=float(np.linalg.norm(d)), radius=radius, count=[_SECTIONS, _SECTIONS // 2])
        m.apply_transform(T)
        self.add(name, m)

    def sphere(self, name: str, center, radius: float, scale=(1.0, 1.0, 1.0)) -> None:
        import trimesh

        m = trimesh.creation.icosphere(subdivisions=2, radius=radius)
        m.apply_scale(np.asarray(scale, float))
        m.apply_translation(np.asarray(center, float))
        self.add(name, m)

    def cone(self, name: str, base, tip, radius: float) -> None:
        import trimesh

        base, tip = np.asarray(base, float), np.asarray(tip, float)
        d = tip - base
        T = trimesh.geometry.align_vectors([0.0, 0.0, 1.0], d / np.linalg.norm(d))
        T[:3, 3] = base
        self.add(name, trimesh.creation.cone(radius=radius, height=float(np.linalg.norm(d)), sections=_SECTIONS, transform=T))

    def build(self, category: str) -> ProceduralShape:
        vs, fs, ls, off = [], [], [], 0
        for i, m in enumerate(self.meshes):
            vs.append(np.asarray(m.vertices, float))
            fs.append(np.asarray(m.faces, np.int64) + off)
            ls.append(np.full(len(m.faces), i, np.int64))
            off += len(m.vertices)
        return ProceduralShape(category, np.concatenate(vs), np.concatenate(fs), np.concatenate(ls), list(self.names))


def _rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _legs(b: _Builder, rng: np.random.Generator, name: str, xs: float, zs: float, top: float, r: float, square: bool) -> None:
    """Four legs under the corners ``(+-xs, +-zs)`` from the floor to height ``top``."""
    splay = rng.uniform(0.0, 0.06) if rng.random() < 0.3 else 0.0
    for sx in (-1, 1):
        for sz in (-1, 1):
            foot = np.array([sx * (xs + splay), 0.0, sz * (zs + splay)])
            head = np.array([sx * xs, top, sz * zs])
            if square and splay == 0.0:
                b.box(name, 0.5 * (foot + head), (2 * r, top, 2 * r))
            else:
                b.cylinder(name, foot, head, r)


def chair(rng: np.random.Generator) -> ProceduralShape:
    b = _Builder()
    w, d = rng.uniform(0.40, 0.62), rng.uniform(0.38, 0.60)
    h, t = rng.uniform(0.38, 0.52), rng.uniform(0.03, 0.08)
    b.box("seat", (0, h - t / 2, 0), (w, t, d))
    base = rng.choice(["legs", "pedestal", "panels"], p=[0.6, 0.25, 0.15])
    seat_bottom = h - t
    if base == "legs":
        r = rng.uniform(0.015, 0.035)
        _legs(b, rng, "leg", w / 2 - r - 0.01, d / 2 - r - 0.01, seat_bottom, r, rng.random() < 0.5)
        if rng.random() < 0.4:  # stretchers between the front and back legs
            y = rng.uniform(0.1, 0.25) * h
            for sx in (-1, 1):
                x = sx * (w / 2 - r - 0.01)
                b.cylinder("stretcher", (x, y, -(d / 2 - r)), (x, y, d / 2 - r), 0.6 * r)
    elif base == "pedestal":
        col = rng.uniform(0.025, 0.05)
        foot = rng.uniform(0.05, 0.1)
        b.cylinder("column", (0, foot, 0), (0, seat_bottom, 0), col)
        n, reach = int(rng.integers(4, 6)), rng.uniform(0.25, 0.35)
        phase = rng.uniform(0, 2 * np.pi)
        for k in range(n):
            a = phase + 2 * np.pi * k / n
            tip = np.array([reach * np.cos(a), 0.03, reach * np.sin(a)])
            b.cylinder("spoke", (0, foot, 0), tip, 0.6 * col)
    else:
        pt = rng.uniform(0.02, 0.04)
        for sx in (-1, 1):
            b.box("side_panel", (sx * (w / 2 - pt / 2), seat_bottom / 2, 0), (pt, seat_bottom, d * rng.uniform(0.8, 1.0)))
    bh, bt = rng.uniform(0.3, 0.6), rng.uniform(0.03, 0.06)
    tilt = rng.uniform(0.0, 0.25)
    R = _rot_x(-tilt)  # lean back (towards -Z)
    pivot = np.array([0.0, h, -d / 2 + bt / 2])

    def back_point(local):  # a point of the back in seat coordinates, leaning about the pivot
        return pivot + R @ np.asarray(local, float)

    style = rng.choice(["solid", "slats", "rails"])
    if style == "solid":
        b.box("back", back_point((0, bh / 2, 0)), (w, bh, bt), R)
    else:
        post = rng.uniform(0.02, 0.035)
        for sx in (-1, 1):
            b.box("back_post", back_point((sx * (w / 2 - post), bh / 2, 0)), (2 * post, bh, bt), R)
        rail = rng.uniform(0.04, 0.09)
        b.box("back_top_rail", back_point((0, bh - rail / 2, 0)), (w, rail, bt), R)
        if style == "slats":
            n = int(rng.integers(2, 7))
            inner = w - 4 * post
            sw = min(inner / (2 * n), rng.uniform(0.02, 0.06))
            for k in range(n):
                x = -inner / 2 + inner * (k + 0.5) / n
                b.box("back_slat", back_point((x, (bh - rail) / 2, 0)), (sw, bh - rail, 0.6 * bt), R)
        else:
            n = int(rng.integers(1, 4))
            for k in range(n):
                y = (bh - rail) * (k + 1) / (n + 1)
                b.box("back_rail", back_point((0, y, 0)), (w - 2 * post, 0.6 * rail, 0.6 * bt), R)
    if rng.random() < 0.4:
        ah, aw = rng.uniform(0.15, 0.25), rng.uniform(0.04, 0.07)
        for sx in (-1, 1):
            x = sx * (w / 2 + aw / 2)
            b.box("arm_rest", (x, h + ah, 0), (aw, 0.03, d * 0.9))
            b.box("arm_support", (x, h + ah / 2, d * 0.35), (0.6 * aw, ah, 0.6 * aw))
    return b.build("chair")


def table(rng: np.random.Generator) -> ProceduralShape:
    b = _Builder()
    h, t = rng.uniform(0.45, 0.8), rng.uniform(0.025, 0.07)
    round_top = rng.random() < 0.3
    if round_top:
        r = rng.uniform(0.35, 0.7)
        b.cylinder("top", (0, h - t, 0), (0, h, 0), r)
        w = d = 2 * r / np.sqrt(2)
    else:
        w, d = rng.uniform(0.6, 1.6), rng.uniform(0.4, 1.0)
        b.box("top", (0, h - t / 2, 0), (w, t, d))
    base = rng.choice(["legs", "pedestal", "trestle"], p=[0.55, 0.25, 0.2])
    under = h - t
    if base == "legs":
        lr = rng.uniform(0.02, 0.05)
        inset = rng.uniform(0.01, 0.08)
        _legs(b, rng, "leg", w / 2 - lr - inset, d / 2 - lr - inset, under, lr, rng.random() < 0.5)
        if rng.random() < 0.35:
            st = rng.uniform(0.015, 0.03)
            b.box("shelf", (0, rng.uniform(0.15, 0.35) * h, 0), (w - 2 * (lr + inset), st, d - 2 * (lr + inset)))
    elif base == "pedestal":
        col = rng.uniform(0.04, 0.1)
        b.cylinder("column", (0, 0.03, 0), (0, under, 0), col)
        if rng.random() < 0.5:
            b.cylinder("foot", (0, 0, 0), (0, 0.03, 0), rng.uniform(0.2, 0.35) * max(w, d) / 0.8)
        else:
            n, reach = int(rng.integers(3, 5)), rng.uniform(0.2, 0.4)
            for k in range(n):
                a = 2 * np.pi * k / n
                b.cylinder("foot", (0, 0.03, 0), (reach * np.cos(a), 0.015, reach * np.sin(a)), 0.5 * col)
    else:
        pt = rng.uniform(0.03, 0.06)
        for sx in (-1, 1):
            b.box("trestle", (sx * (w / 2 - 0.1), under / 2, 0), (pt, under, d * rng.uniform(0.6, 0.9)))
        b.box("crossbar", (0, rng.uniform(0.2, 0.5) * under, 0), (w - 0.2, 0.04, 0.04))
    return b.build("table")


def airplane(rng: np.random.Generator) -> ProceduralShape:
    b = _Builder()
    L, fr = rng.uniform(1.6, 2.6), rng.uniform(0.09, 0.18)
    b.capsule("fuselage", (0, 0, -L / 2), (0, 0, L / 2), fr)
    span, chord = rng.uniform(1.4, 2.6), rng.uniform(0.2, 0.45)
    wt = rng.uniform(0.02, 0.04)
    sweep = rng.uniform(0.0, 0.6)  # radians, about Y
    dihedral = rng.uniform(-0.05, 0.12)
    wing_z = rng.uniform(-0.15, 0.2) * L
    wing_y = rng.uniform(-0.6, 0.6) * fr
    half = span / 2
    for sx in (-1, 1):
        R = _rot_y(sx * sweep) @ _rot_z(sx * dihedral)
        center = np.array([0.0, wing_y, wing_z]) + R @ np.array([sx * half / 2, 0.0, 0.0])
        b.box("wing", center, (half, wt, chord), R)
    engines = int(rng.choice([0, 2, 4], p=[0.25, 0.5, 0.25]))
    er, el = rng.uniform(0.04, 0.08), rng.uniform(0.2, 0.4)
    if engines == 2 and rng.random() < 0.3:  # a pair on the rear fuselage
        z = -L / 2 + rng.uniform(0.25, 0.4) * L
        for sx in (-1, 1):
            at = np.array([sx * (fr + er), 0.3 * fr, z])
            b.cylinder("engine", at - (0, 0, el / 2), at + (0, 0, el / 2), er)
    else:
        for k in range(engines // 2):
            frac = (0.35, 0.7)[k] if engines == 4 else rng.uniform(0.3, 0.5)
            for sx in (-1, 1):
                R = _rot_y(sx * sweep) @ _rot_z(sx * dihedral)
                at = np.array([0.0, wing_y, wing_z]) + R @ np.array([sx * frac * half, 0.0, 0.0])
                at = at + np.array([0.0, -(er + wt), 0.1 * chord])
                b.cylinder("engine", at - (0, 0, el / 2), at + (0, 0, el / 2), er)
    _tail(b, rng, L, fr, sweep)
    return b.build("airplane")


def light_airplane(seed: int) -> ProceduralShape:
    """A seeded propeller plane, biplane or glider (+Z nose): a short fuselage with straight wings
    near the nose (a second one above for a biplane) and a propeller, or a glider's long thin wings;
    the jets of :func:`airplane` have their wings mid-fuselage."""
    rng = np.random.default_rng([seed, 2])
    kind = str(rng.choice(("propeller", "biplane", "glider"), p=(0.4, 0.4, 0.2)))
    b = _Builder()
    L, fr = rng.uniform(1.2, 2.0), rng.uniform(0.08, 0.15)
    b.capsule("fuselage", (0, 0, -L / 2), (0, 0, L / 2), fr)
    glider = kind == "glider"
    span = rng.uniform(2.6, 3.6) if glider else rng.uniform(1.4, 2.2)
    chord = rng.uniform(0.1, 0.18) if glider else rng.uniform(0.25, 0.45)
    wing_z = rng.uniform(0.05, 0.2) * L if glider else rng.uniform(0.15, 0.32) * L
    ys = [rng.uniform(-0.6, 0.6) * fr] if kind != "biplane" else [-0.8 * fr, -0.8 * fr + rng.uniform(0.3, 0.5)]
    for k, wing_y in enumerate(ys):
        for sx in (-1, 1):
            R = _rot_z(sx * rng.uniform(0.0, 0.08))
            center = np.array([0.0, wing_y, wing_z + 0.05 * k]) + R @ np.array([sx * span / 4, 0.0, 0.0])
            b.box("wing", center, (span / 2, rng.uniform(0.02, 0.04), chord), R)
    if kind == "biplane":  # struts between the wings
        for sx in (-1, 1):
            at = np.array([sx * span * rng.uniform(0.25, 0.4), 0.0, wing_z])
            b.cylinder("strut", at + (0, ys[0], 0), at + (0, ys[1], 0), 0.012)
    if not glider:  # two blades across the nose
        d, tip = rng.uniform(0.3, 0.6), np.array([0.0, 0.0, L / 2 + fr + 0.02])
        b.box("propeller", tip, (d, 0.04, 0.02))
        b.box("propeller", tip, (0.04, d, 0.02))
    _tail(b, rng, L, fr, 0.0)
    return b.build("airplane")


def _tail(b: _Builder, rng: np.random.Generator, L: float, fr: float, sweep: float) -> None:
    """A fin (one, T-tail or twin) and a horizontal stabiliser at the rear (-Z) of a fuselage of length ``L``."""
    tail_z = -L / 2 + rng.uniform(0.05, 0.15)
    fin_h, fin_c = rng.uniform(0.2, 0.45), rng.uniform(0.2, 0.35)
    fin_sweep = rng.uniform(0.0, 0.5)
    Rf = _rot_x(fin_sweep)
    tail = rng.choice(["conventional", "t_tail", "twin_fin"], p=[0.55, 0.25, 0.2])
    stab_span, stab_c = rng.uniform(0.35, 0.8), rng.uniform(0.12, 0.25)
    if tail == "twin_fin":  # two fins at the stabiliser tips
        for sx in (-1, 1):
            at = np.array([sx * stab_span / 2, 0.0, tail_z])
            b.box("vertical_fin", at + Rf @ np.array([0.0, fin_h / 2, 0.0]), (0.02, fin_h, fin_c), Rf)
    else:
        at = np.array([0.0, fr * 0.5, tail_z])
        b.box("vertical_fin", at + Rf @ np.array([0.0, fin_h / 2, 0.0]), (0.02, fin_h, fin_c), Rf)
    t_tail = tail == "t_tail"
    stab_y = 0.0 if tail == "twin_fin" else fr * 0.5 + (fin_h * np.cos(fin_sweep) if t_tail else 0.0)
    stab_z = tail_z - (fin_h * np.sin(fin_sweep) if t_tail else 0.0)
    for sx in (-1, 1):
        R = _rot_y(sx * sweep * 0.8)
        b.box("horizontal_stabilizer", np.array([0.0, stab_y, stab_z]) + R @ np.array([sx * stab_span / 4, 0.0, 0.0]),
              (stab_span / 2, 0.02, stab_c), R)


def _gait(rng: np.random.Generator, front: bool, side: int, sprawl: float) -> np.ndarray:
    """A leg's turn about its top: swung forward (front legs) or back (hind legs) as in a gallop or
    a leap, and splayed sideways by ``sprawl`` radians (a lizard-like stance)."""
    swing = rng.uniform(-0.3, 1.3) * (-1.0 if front else 1.0)
    return _rot_z(side * sprawl) @ _rot_x(swing)


def _sitting(rng: np.random.Generator, y: float, bl: float, br: float, leg_r: float):
    """The map of a standing animal's body onto a sitting one: raised by 29-63 degrees about its
    hips, which are lowered onto the ground."""
    turn, hip = _rot_x(-rng.uniform(0.5, 1.1)), np.array([0.0, y, -bl / 2])
    seat = np.array([0.0, br + leg_r, -bl / 2])
    return lambda p: (np.asarray(p) - hip) @ turn.T + seat


def animal(rng: np.random.Generator, pose: np.random.Generator | None = None) -> ProceduralShape:
    """A four-legged animal standing; with ``pose``, running or leaping (legs swung, the body
    pitched by up to 35 degrees), sprawling (legs splayed) or sitting (body raised on straight
    front legs, hind legs folded on the ground), as real animals are posed. The pose draws from its
    own generator, so a seed's standing animal is the same either way."""
    b = _Builder()
    kind = None if pose is None else str(pose.choice(("run", "sprawl", "sit"), p=(0.55, 0.2, 0.25)))
    sprawl = pose.uniform(0.5, 1.4) if kind == "sprawl" else 0.0
    bl, br = rng.uniform(0.6, 1.3), rng.uniform(0.12, 0.28)
    leg_len, leg_r = rng.uniform(0.3, 0.9), rng.uniform(0.03, 0.07)
    y = leg_len + br * 0.5
    sit = _sitting(pose, y, bl, br, leg_r) if kind == "sit" else None
    b.capsule("torso", (0, y, -bl / 2), (0, y, bl / 2), br)
    for sz in (-1, 1):
        for sx in (-1, 1):
            top = np.array([sx * br * 0.55, y - br * 0.3, sz * bl * 0.45])
            foot = top + np.array([sx * rng.uniform(0.0, 0.05), 0.0, sz * rng.uniform(-0.05, 0.1)])
            foot[1] = leg_r
            if sit is not None:  # front legs straight down, hind legs forward along the ground
                top = sit(top)
                foot = np.array([top[0], leg_r, top[2] + (0.05 if sz > 0 else 0.8 * leg_len)])
            elif kind is not None:
                foot = top + _gait(pose, sz > 0, sx, sprawl) @ (foot - top)
            b.capsule("leg", foot, top, leg_r)
    neck_len, neck_angle = rng.uniform(0.15, 0.9), rng.uniform(0.3, 1.3)  # from horizontal
    nr = rng.uniform(0.5, 0.8) * br * 0.6
    n0 = np.array([0.0, y + br * 0.3, bl / 2 + br * 0.3])
    n1 = n0 + neck_len * np.array([0.0, np.sin(neck_angle), np.cos(neck_angle)])
    b.capsule("neck", n0, n1, nr)
    hr = rng.uniform(0.08, 0.16)
    snout = rng.uniform(1.0, 1.8)
    hc = n1 + np.array([0.0, 0.0, hr * 0.6])
    b.sphere("head", hc, hr, (1.0, 0.9, snout))
    if rng.random() < 0.7:
        el = rng.uniform(0.05, 0.14)
        for sx in (-1, 1):
            base = hc + np.array([sx * hr * 0.5, hr * 0.7, -hr * 0.2])
            b.cone("ear", base, base + np.array([sx * 0.3 * el, el, -0.2 * el]), rng.uniform(0.02, 0.04))
    if rng.random() < 0.25:
        hl = rng.uniform(0.1, 0.3)
        for sx in (-1, 1):
            base = hc + np.array([sx * hr * 0.4, hr * 0.8, 0.0])
            b.cone("horn", base, base + np.array([sx * 0.4 * hl, hl, -0.3 * hl]), 0.025)
    if rng.random() < 0.85:
        tl, ta = rng.uniform(0.1, 0.7), rng.uniform(-0.9, 0.6)
        t0 = np.array([0.0, y + br * 0.2, -bl / 2 - br * 0.7])
        b.capsule("tail", t0, t0 + tl * np.array([0.0, np.sin(ta), -np.cos(ta)]), rng.uniform(0.015, 0.05))
    shape = b.build("animal")
    if sit is not None:  # the legs were placed sitting already
        legs = [k for k, n in enumerate(shape.part_names) if n == "leg"]
        body = np.setdiff1d(np.arange(len(shape.vertices)), shape.faces[np.isin(shape.labels, legs)])
        shape.vertices[body] = sit(shape.vertices[body])
    elif kind is not None:  # rearing up or diving, about the middle of the torso
        centre = np.array([0.0, y, 0.0])
        shape.vertices = (shape.vertices - centre) @ _rot_x(pose.uniform(-0.6, 0.6)).T + centre
    return shape


_GENERATORS = {"chair": chair, "table": table, "airplane": airplane, "animal": animal}


def generate(category: str, seed: int) -> ProceduralShape:
    """The procedural shape of ``category`` for ``seed`` (deterministic)."""
    if category not in _GENERATORS:
        raise ShapeHandlesError(f"unknown procedural category {category!r}; known: {', '.join(CATEGORIES)}")
    return _GENERATORS[category](np.random.default_rng(seed))


def posed_animal(seed: int) -> ProceduralShape:
    """The animal of ``seed`` in a seeded running, leaping, sprawling or sitting pose (:func:`animal`)."""
    return animal(np.random.default_rng(seed), np.random.default_rng([seed, 1]))
