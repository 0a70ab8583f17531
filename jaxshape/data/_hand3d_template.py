"""The hand's template mesh: "a mesh drawn on a glove" (Heap 1998, §6.2.5, §6.2.7).

The thesis hand-labelled a 498-vertex simplex mesh on a rubber glove. Here the generator
plays the human: the vertices of `simplex_sphere(frequency)` (500 at `f = 5`) are placed on
the rest hand's surface, which gives every vertex a known position on the hand in any pose.

**Construction.** On the unit sphere, each digit gets a spherical cap round a direction in
the `z = 0` plane (the five caps side by side round the equator: thumb, index, middle, ring,
little), sized by the digit's share of the hand's surface area. A cap vertex at angle `δ`
from its cap's centre and azimuth `ω` round it goes to the digit's straight rest surface at
arc length `t(δ)` from the fingertip (equal-area: the cap's area fraction within `δ` equals
the digit's within `t`) and angle `ω` round its axis (`ω = 0` on the back, `+z`). Every
other vertex goes onto the palm: its longitude is warped piecewise-linearly so that the caps'
edges meet the digits' attachments on the palm's rim, its `sin(latitude)` picks the height on
the rim (`|sin| < 0.6`) or the distance from the centre on the flat faces. Then the mesh is
relaxed (`lax.fori_loop`): a damped tangential Laplacian step (every vertex towards its
three neighbours' centroid, within the surface's tangent plane) and a closest-point
projection onto the surface (`p - sdf(p) ∇sdf(p)`, twice), a few hundred times, which spreads
the vertices evenly and unfolds the seams between the two maps.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from .._validation import check_positive_int
from ..mesh import SimplexTopology, simplex_sphere
from ._hand3d import (
    _DEFAULT_CENTRE,
    _DEFAULT_SCALE,
    PALM_CENTRE,
    PALM_CORE,
    PALM_CORNER,
    PALM_RADIUS,
    Hand3DPose,
    _check_placement,
    _digit_chains,
    _part_transforms_hand,
    check_pose,
    rest_segments,
)

_CAP_LAT = math.radians(40.0)  # the digits' caps' half-height in latitude
_RIM = math.sin(math.radians(45.0))  # |sin(latitude)| below which palm vertices go on the rim
_WRIST_GAP = math.radians(80.0)  # longitude between the little finger's and thumb's caps


def _ellipse_cos(b):
    """Mean of cos(latitude) over an ellipse of half-height `b` (area factor on the sphere)."""
    t = np.linspace(-1, 1, 2001)
    w = np.sqrt(1 - t**2)
    return float(np.sum(w * np.cos(b * t)) / np.sum(w))


class HandTemplate(NamedTuple):
    """The template mesh on the rest hand and each vertex's place on its part.

    **Fields:**
    - `topology`: the `SimplexTopology` of `simplex_sphere(frequency)`.
    - `rest_points`: `(V, 3)` the vertices on the rest hand (world coordinates of the default
      256x256x48 placement).
    - `part`: `(V,)` int32, the part each vertex lies on (0 palm, `1 + 3 f + s` finger `f`
      segment `s`, 13-15 the thumb).
    - `local`: `(V, 3)` each vertex in its part's rest frame (origin at the part's proximal
      joint, the palm's at its centre; axes: the digit's lateral, distal and `z` directions).
    """

    topology: SimplexTopology
    rest_points: Float[Array, "V 3"]
    part: Int[Array, " V"]
    local: Float[Array, "V 3"]


def _part_frames():
    """Rest frames `(R (16,3,3) columns = axes, origin (16,3))` in the hand frame."""
    rs, os = [np.eye(3)], [np.array(PALM_CENTRE)]
    for base, d, lat, lengths, _ in _digit_chains():
        joint = base.copy()
        for length in lengths:
            rs.append(np.stack([lat, -d, np.array([0.0, 0.0, 1.0])], axis=1))
            os.append(joint.copy())
            joint = joint + length * d
    return np.array(rs), np.array(os)


# ----------------------------------------------------------------- the initial map (numpy)
def _digit_area(lengths, radii, exit_from_base):
    r_tip = radii[-1]
    r_mean = float(np.mean(radii))
    tube = sum(lengths) - exit_from_base
    return r_tip, r_mean, tube, 2 * math.pi * r_tip**2 + 2 * math.pi * r_mean * tube


def _exit_distance(base, d):
    """How far along `d` from `base` the digit's axis leaves the palm (bisection)."""
    lo, hi = 0.0, 80.0
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        inside = float(_palm_sdf_np((base + mid * d)[None])[0]) < 0
        lo, hi = (mid, hi) if inside else (lo, mid)
    return lo


def _core_boundary(psi):
    """Points of the palm core's boundary on rays at in-plane angles `psi` (from `-y` to `+x`)."""
    c = np.array(PALM_CENTRE[:2])
    ray = np.stack([np.sin(psi), -np.cos(psi)], axis=-1)
    half = np.array(PALM_CORE) - PALM_CORNER

    def core_sdf(p):
        d = np.abs(p - c) - half
        out = np.linalg.norm(np.maximum(d, 0), axis=-1) + np.minimum(d.max(-1), 0)
        return out - PALM_CORNER

    lo, hi = np.zeros(len(psi)), np.full(len(psi), 100.0)
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        inside = core_sdf(c + mid[:, None] * ray) < 0
        lo, hi = np.where(inside, mid, lo), np.where(inside, hi, mid)
    p = c + lo[:, None] * ray
    eps = 1e-4
    grad = np.stack([core_sdf(p + [eps, 0]) - core_sdf(p - [eps, 0]),
                     core_sdf(p + [0, eps]) - core_sdf(p - [0, eps])], axis=-1)
    return p, grad / np.linalg.norm(grad, axis=-1, keepdims=True)


def _initial_points(unit: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    chains = _digit_chains()
    info = []
    for base, d, _, lengths, radii in chains:
        exit_ = _exit_distance(base, d)
        r_tip, r_mean, tube, area = _digit_area(lengths, radii, exit_)
        exit_point = base + exit_ * d
        psi = math.atan2(exit_point[0] - PALM_CENTRE[0], -(exit_point[1] - PALM_CENTRE[1]))
        info.append(dict(base=base, d=d, lengths=lengths, r_tip=r_tip, r_mean=r_mean,
                         tube=tube, area=area, psi=psi, halfwidth=math.atan2(
                             radii[0], np.linalg.norm(exit_point[:2] - PALM_CENTRE[:2]))))
    palm_area = 30000.0
    total = palm_area + sum(i["area"] for i in info)
    # elliptical caps: half-height `_CAP_LAT` in latitude, half-width chosen for the area share
    b = _CAP_LAT
    caps = [4 * math.pi * i["area"] / total / (math.pi * b * _ellipse_cos(b)) for i in info]
    order = [4, 0, 1, 2, 3]  # round the equator: thumb, index, middle, ring, little
    gap = (2 * math.pi - 2 * sum(caps) - _WRIST_GAP) / 4
    centres_phi, phi = {}, 0.0
    for n, k in enumerate(order):
        centres_phi[k] = phi + caps[k]
        phi += 2 * caps[k] + (gap if n < 4 else 0.0)
    shift = -0.5 * (centres_phi[1] + centres_phi[2])  # middle-of-fingers faces -y
    for k in order:
        centres_phi[k] += shift
    lon = np.arctan2(unit[:, 0], -unit[:, 1])
    lat = np.arcsin(np.clip(unit[:, 2], -1, 1))
    lat_sin = np.sin(lat)
    out = np.zeros_like(unit)
    region = np.zeros(len(unit), np.int32)
    z_axis = np.array([0.0, 0.0, 1.0])
    for k, i in enumerate(info):
        dphi = np.mod(lon - centres_phi[k] + math.pi, 2 * math.pi) - math.pi
        u_, v_ = dphi / caps[k], lat / b
        rho = np.hypot(u_, v_)
        mine = rho < 1
        omega = np.arctan2(-u_[mine], v_[mine])
        frac = rho[mine] ** 2
        area = frac * i["area"]
        r3 = i["r_tip"]
        cap_area = 2 * math.pi * r3**2
        tip_t = np.arccos(np.clip(1 - area / cap_area, -1, 1))  # polar angle on the tip
        along = np.where(area < cap_area, 0.0, (area - cap_area) / (2 * math.pi * i["r_mean"]))
        d = i["d"]
        radial = np.cos(omega)[:, None] * z_axis + np.sin(omega)[:, None] * np.cross(d, z_axis)
        tip_centre = i["base"] + sum(i["lengths"]) * d
        on_tip = tip_centre + r3 * (np.cos(tip_t)[:, None] * d + np.sin(tip_t)[:, None] * radial)
        on_tube = tip_centre - along[:, None] * d + i["r_mean"] * radial
        out[mine] = np.where((area < cap_area)[:, None], on_tip, on_tube)
        region[mine] = k + 1
    assigned = region > 0
    # palm: warp longitudes so cap edges meet the digits' attachments
    knots_phi, knots_psi = [], []
    for k in order:
        knots_phi += [centres_phi[k] - caps[k], centres_phi[k] + caps[k]]
        knots_psi += [info[k]["psi"] - info[k]["halfwidth"], info[k]["psi"] + info[k]["halfwidth"]]
    knots_phi, knots_psi = np.array(knots_phi), np.array(knots_psi)
    start = knots_phi[0]
    kp = np.unwrap(knots_phi - start) + start
    ks = np.unwrap(knots_psi)
    kp = np.concatenate([kp, [kp[0] + 2 * math.pi]])
    ks = np.concatenate([ks, [ks[0] + 2 * math.pi]])
    palm = ~assigned
    lp = np.mod(lon[palm] - start, 2 * math.pi) + start
    psi = np.interp(lp, kp, ks)
    edge, normal = _core_boundary(psi)
    eta = lat_sin[palm]
    c2 = np.array(PALM_CENTRE[:2])
    gamma = np.clip(eta / _RIM, -1, 1) * (math.pi / 2)
    rim = np.concatenate([edge + PALM_RADIUS * np.cos(gamma)[:, None] * normal,
                          (PALM_RADIUS * np.sin(gamma))[:, None]], axis=1)
    s = np.clip((1 - np.abs(eta)) / (1 - _RIM), 0, 1)[:, None]
    face = np.concatenate([c2 + s * (edge - c2), (np.sign(eta) * PALM_RADIUS)[:, None]], axis=1)
    out[palm] = np.where((np.abs(eta) < _RIM)[:, None], rim, face)
    return out, region


# ----------------------------------------------------------------- relaxation (numpy)
_PART_REGION = np.array([0] + [1 + p // 3 for p in range(15)], dtype=np.int32)
_SEG_A, _SEG_B, _SEG_R = rest_segments()
_STEP, _ANCHOR = 0.5, 0.02  # relaxation step and pull back to the initial map
_UNFOLD_ITER, _UNFOLD_STEP, _UNFOLD_COS = 400, 0.03, 0.2  # unfolding: cos(normal, gradient)


def _palm_sdf_np(q):
    """`_palm_sdf` in numpy (float64), rest frame points `(N, 3)` -> `(N,)`."""
    return _palm_closest(q)[0]


def _palm_closest(q):
    """The palm's signed distance and its closest point on the ball-swept core `(N,)`,
    `(N, 3)`: the core is a planar rounded rectangle, a convex set, so the distance is exact."""
    c = np.asarray(PALM_CENTRE)
    half = np.asarray(PALM_CORE) - PALM_CORNER
    inner = c[:2] + np.clip(q[:, :2] - c[:2], -half, half)
    v = q[:, :2] - inner
    r = np.linalg.norm(v, axis=1, keepdims=True)
    planar = inner + np.where(r > PALM_CORNER, PALM_CORNER / np.maximum(r, 1e-12), 1.0) * v
    near = np.concatenate([planar, np.full((len(q), 1), c[2])], axis=1)
    return np.linalg.norm(q - near, axis=1) - PALM_RADIUS, near


def _rest_parts(p):
    """Per-part signed distances `(N, 16)` of the rest hand at hand-frame points `(N, 3)`
    and their unit gradients `(N, 16, 3)` (exact: capsules and the ball-swept palm)."""
    ab = _SEG_B - _SEG_A
    ap = p[:, None, :] - _SEG_A
    t = np.clip(np.sum(ap * ab, -1) / np.sum(ab * ab, -1), 0.0, 1.0)
    off = ap - t[..., None] * ab
    palm, near = _palm_closest(p)
    off = np.concatenate([(p - near)[:, None], off], axis=1)
    r = np.maximum(np.linalg.norm(off, axis=-1), 1e-12)
    d = r - np.concatenate([[PALM_RADIUS], _SEG_R])
    return d, off / r[..., None]


def _rest_part_sdf(p):
    return _rest_parts(p)[0]


def _region_value_grad(p, own, parts=None):
    """Signed distance (and gradient) of each vertex's own region (palm or one digit) of the
    rest surface: `max(own parts, -other parts)`; `own=None`: the whole hand."""
    d, g = _rest_parts(p) if parts is None else parts
    idx = np.arange(len(p))
    if own is None:
        k = np.argmin(d, axis=1)
        return d[idx, k], g[idx, k]
    dm = np.where(own, d, np.inf)
    do = np.where(own, np.inf, d)
    km, ko = np.argmin(dm, axis=1), np.argmin(do, axis=1)
    mine, other = dm[idx, km], do[idx, ko]
    use = (mine >= -other)[:, None]
    return np.maximum(mine, -other), np.where(use, g[idx, km], -g[idx, ko])


def _project(p, own, n=2):
    for _ in range(n):
        d, g = _region_value_grad(p, own)
        p = p - d[:, None] * g
    return p


def _relax(points, own, neighbours, free, n_iter: int, step: float, anchor: float):
    """Tangential spring smoothing with closest-point projection, each vertex kept on its own
    region (palm or one digit) of the surface (`own (V, 16)`: the region's parts) and the
    vertices with `free = 0` fixed: every vertex moves towards the edge-length-weighted mean
    of its three neighbours (long edges pull harder, which evens out the edge lengths instead
    of shrinking the mesh off the fingertips), plus a weak pull back to its initial place,
    with the move's normal component removed."""
    start = _project(points, own)
    p = start
    for _ in range(n_iter):
        e = p[neighbours] - p[:, None]
        w = np.linalg.norm(e, axis=-1)
        lap = np.sum(w[..., None] * e, axis=1) / np.maximum(np.sum(w, axis=1, keepdims=True),
                                                            1e-12)
        _, g = _region_value_grad(p, own)
        move = step * lap + anchor * (start - p)
        move = free * (move - np.sum(move * g, axis=1, keepdims=True) * g)
        p = _project(p + move, own)
    return p


def _unit(v):
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def _unfold(p, own, triangles, neighbours, free, n_iter: int, step: float, tau: float):
    """Push apart the vertices of every triangle whose normal is within `acos(tau)` of
    facing inward: the fan triangles (against the surface's gradient at their centroid and
    the mean of their vertices') and each vertex's neighbour triangle (against the gradient
    at the vertex). A step up the gradient of `((b - a) x (c - a)) . g`, tangentially, then
    projection onto the region."""
    vert = np.arange(len(p))
    for _ in range(n_iter):
        parts = _rest_parts(p)
        _, g = _region_value_grad(p, own, parts)
        _, gu = _region_value_grad(p, None, parts)
        _, gc = _region_value_grad(p[triangles].mean(axis=1), None)
        sets = ((triangles, _unit(gu[triangles].sum(axis=1))), (triangles, gc),
                (neighbours, gu[vert]))
        force = np.zeros_like(p)
        n_bad = 0
        for tris, gt in sets:
            a, b, c = p[tris[:, 0]], p[tris[:, 1]], p[tris[:, 2]]
            n = np.cross(b - a, c - a)
            cos = np.sum(n * gt, axis=1) / np.maximum(np.linalg.norm(n, axis=1), 1e-12)
            bad = cos < tau
            n_bad += int(np.sum(bad))
            for k, (u, v) in enumerate(((b, c), (c, a), (a, b))):
                np.add.at(force, tris[bad, k], np.cross(u[bad] - v[bad], gt[bad]))
        if n_bad == 0:
            break
        move = step * force
        move = free * (move - np.sum(move * g, axis=1, keepdims=True) * g)
        p = _project(p + move, own, 1)
    return p


def _tip_points() -> np.ndarray:
    """Each digit's tip point (the distal capsule's far pole), `(5, 3)` hand frame."""
    return np.array([b + (sum(lengths) + r[-1]) * d for b, d, _, lengths, r in _digit_chains()])


@functools.lru_cache(maxsize=8)
def _template(frequency: int, n_iter: int):
    topology, unit = simplex_sphere(frequency)
    unit = np.asarray(unit, dtype=np.float64)
    neighbours = np.asarray(topology.neighbours)
    start, region = _initial_points(unit)
    tips = _tip_points()  # the vertex mapped nearest each fingertip is pinned on it
    pins = np.argmin(np.linalg.norm(start[None] - tips[:, None], axis=-1), axis=1)
    start[pins] = tips
    free = np.ones((len(start), 1))
    free[pins] = 0.0
    own = _PART_REGION[None, :] == region[:, None]  # (V, 16)
    hand = _relax(start, own, neighbours, free, n_iter, _STEP, _ANCHOR)
    hand = _unfold(hand, own, np.asarray(topology.triangles), neighbours, free, _UNFOLD_ITER,
                   _UNFOLD_STEP, _UNFOLD_COS)
    hand = _project(hand, None)
    parts = np.argmin(_rest_part_sdf(hand), axis=-1).astype(np.int32)
    rot, origin = _part_frames()
    local = np.einsum("vji,vj->vi", rot[parts], hand - origin[parts])
    centre = np.asarray(_DEFAULT_CENTRE)
    return HandTemplate(topology, jnp.asarray(hand * _DEFAULT_SCALE + centre, jnp.float32),
                        jnp.asarray(parts), jnp.asarray(local, jnp.float32))


def hand3d_template(frequency: int = 5, *, n_iter: int = 150) -> HandTemplate:
    """The template simplex mesh drawn on the rest hand (Heap 1998, §6.2.7).

    Deterministic and cached. See the module docstring for the construction.

    **Arguments:**
    - `frequency`: `f >= 1` of `simplex_sphere` (`20 f²` vertices; 500 at `f = 5`).
    - `n_iter`: relaxation iterations.

    **Returns:** a `HandTemplate`.
    """
    f = check_positive_int(frequency, "frequency")
    n = check_positive_int(n_iter, "n_iter", minimum=0)
    return _template(f, n)


def _check_template(template) -> HandTemplate:
    if not isinstance(template, HandTemplate):
        raise ValueError(f"template: expected a HandTemplate, got {type(template).__name__}")
    return template


def _posed_vertices(template, pose, scale, centre):
    r, t = _part_transforms_hand(pose)
    rot, origin = _part_frames()
    rot, origin = jnp.asarray(rot, jnp.float32), jnp.asarray(origin, jnp.float32)
    part = template.part
    rest = jnp.einsum("vij,vj->vi", rot[part], template.local) + origin[part]
    posed = jnp.einsum("vij,vj->vi", r[part], rest) + t[part]
    return scale * posed + centre


_posed_vertices_jit = jax.jit(_posed_vertices)


def hand3d_vertices(
    template: HandTemplate, pose: Hand3DPose, *, scale: float = _DEFAULT_SCALE,
    centre=_DEFAULT_CENTRE,
) -> Float[Array, "V 3"]:
    """Where every template vertex lies on the hand in `pose`: the ground-truth
    correspondence (each vertex moves rigidly with its part).

    **Arguments:**
    - `template`: a `HandTemplate`.
    - `pose`: a `Hand3DPose`.
    - `scale`, `centre`: the placement (default: the 256x256x48 volume).

    **Returns:** `(V, 3)` world points.
    """
    template = _check_template(template)
    pose = check_pose(pose)
    scale, c = _check_placement(scale, centre)
    return _posed_vertices_jit(template, pose, scale, c)


@functools.lru_cache(maxsize=32)
def _guide_order(template_key, n: int, rest: bytes, shape) -> np.ndarray:
    del template_key
    pts = np.frombuffer(rest, dtype=np.float32).reshape(shape).astype(np.float64)
    seeds = []
    centre = np.array(_DEFAULT_CENTRE)
    for base, d, _, lengths, radii in _digit_chains():  # fingertips, then knuckles
        seeds.append(base + (sum(lengths) + radii[-1]) * d + centre)
    for base, *_ in _digit_chains():
        seeds.append(base + np.array([0.0, 0.0, PALM_RADIUS]) + centre)
    chosen: list[int] = []
    for s in seeds:
        dist = np.linalg.norm(pts - s, axis=1)
        dist[chosen] = np.inf
        chosen.append(int(np.argmin(dist)))
        if len(chosen) == n:
            return np.array(chosen, dtype=np.int32)
    dmin = np.min(np.linalg.norm(pts[:, None] - pts[chosen][None], axis=-1), axis=1)
    while len(chosen) < n:
        k = int(np.argmax(dmin))
        chosen.append(k)
        dmin = np.minimum(dmin, np.linalg.norm(pts - pts[k], axis=1))
    return np.array(chosen, dtype=np.int32)


def hand3d_guides(
    template: HandTemplate, pose: Hand3DPose, n: int, *, scale: float = _DEFAULT_SCALE,
    centre=_DEFAULT_CENTRE,
) -> tuple[Int[Array, " n"], Float[Array, "n 3"]]:
    """`n` "hand-placed" guide points (Heap 1998, §6.2.6-6.2.7; the thesis placed about 80 for
    the first scan, 25 for later ones): the vertices nearest the five fingertips, then the five
    knuckles, then farthest-point sampling on the rest mesh; deterministic.

    **Arguments:**
    - `template`: a `HandTemplate`.
    - `pose`: the `Hand3DPose` of the scan.
    - `n`: the number of guides, `1 <= n <= V`.
    - `scale`, `centre`: the placement (default: the 256x256x48 volume).

    **Returns:** `(index (n,) int32, target (n, 3))`: distinct vertex indices and their posed
    positions (eq. 6.3's `D_i`).
    """
    template = _check_template(template)
    v = int(template.rest_points.shape[0])
    n = check_positive_int(n, "n")
    if n > v:
        raise ValueError(f"n: expected at most {v} guides (one per vertex), got {n}")
    rest = np.asarray(template.rest_points, dtype=np.float32)
    index = _guide_order(id(template.topology), n, rest.tobytes(), rest.shape)
    targets = hand3d_vertices(template, pose, scale=scale, centre=centre)
    return jnp.asarray(index), targets[jnp.asarray(index)]
