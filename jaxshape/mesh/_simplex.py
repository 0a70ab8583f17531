"""Simplex-mesh geometry and physics: the simplex angle, the metric parameters, Delingette's
internal (regularising) force and the damped Newtonian step (Heap 1998, §6.2.3-6.2.4, eq. 6.2;
Delingette, "Simplex meshes: a general representation for 3D shape reconstruction", INRIA
RR-2214, 1994).

For a vertex `P` with neighbours `P1, P2, P3` (counter-clockwise from outside):

- `n` is the unit normal of the neighbours' plane, `(P2 - P1) x (P3 - P1)` normalised, outward
  (`jaxshape.mesh.vertex_normals`); `h = (P - P1) . n` is `P`'s height above that plane and
  `F = P - h n` its projection.
- `C`, `r` are the centre and radius of the circle through `P1, P2, P3`; `d = |F - C|`.
- `S` is the sphere through `P, P1, P2, P3`, centre `O`, radius `R`; `O = C + z0 n` with
  `z0 = (d² + h² - r²) / (2h)`.
- The simplex angle `φ ∈ (-π, π]` is Delingette's: `sin φ = (r/R) sign(h)` and `|cos φ| =
  |O - C| / R = sqrt(R² - r²) / R`, with `cos φ > 0` exactly when `P` lies on the smaller of
  the two caps the neighbours' plane cuts off `S` (`O` and `P` on opposite sides of the plane,
  equivalently `|P - C| < r`). Written with the normal turned towards `P` this is Delingette's
  `cos φ = sign((C - O) . n) |O - C| / R`; with a fixed `n` the sign must follow `P`'s side, or
  `φ` would jump by π as `P` crosses a flat neighbourhood. The closed form used here is
  `φ = atan2(2 r h, r² - |P - C|²)`. So `φ = 0` on a flat neighbourhood, `φ > 0` where the
  surface is convex (bulges outwards), `φ < 0` where it is concave, and for vertices on a
  sphere of radius `ρ`, `sin φ = r / ρ`.
- The metric parameters `ε1, ε2, ε3` are the barycentric coordinates of `F` in the triangle
  `P1 P2 P3` (`F = Σ ε_j P_j`, `Σ ε_j = 1`).

Inverting: the point with metric parameters `ε` and simplex angle `Φ` over the current
neighbours is `Σ ε_j P_j + L(r, d, Φ) n` with `d = |Σ ε_j P_j - C|` and Delingette's height

`L(r, d, Φ) = (r² - d²) tan Φ / (χ sqrt(r² + (r² - d²) tan² Φ) + r)`, `χ = 1` if `|Φ| < π/2`
else `-1`,

computed here in the equivalent form without `tan` (multiply through by `cos Φ`):
`L = (r² - d²) sin Φ / (sqrt(r² cos² Φ + (r² - d²) sin² Φ) + r cos Φ)`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._validation import ArrayIn, as_float_array, check_finite, check_positive_float, is_tracer
from ._topology import SimplexTopology, vertex_normals

_TINY = 1e-12


def _safe_div(a, b):
    ok = jnp.abs(b) > _TINY
    return jnp.where(ok, a / jnp.where(ok, b, 1.0), 0.0)


def _neighbourhood(points, neighbours):
    """Per vertex: `P1, P2, P3`, the unit normal `n`, the circumcentre `C` and radius `r`."""
    p1, p2, p3 = (points[neighbours[:, k]] for k in range(3))
    n = vertex_normals(points, neighbours)
    a, b = p1 - p3, p2 - p3
    axb = jnp.cross(a, b)
    denom = 2.0 * jnp.sum(axb * axb, axis=-1, keepdims=True)
    num = jnp.cross(
        jnp.sum(a * a, -1, keepdims=True) * b - jnp.sum(b * b, -1, keepdims=True) * a, axb
    )
    centre = p3 + _safe_div(num, denom)
    radius = jnp.linalg.norm(p1 - centre, axis=-1)
    return p1, p2, p3, n, centre, radius


def _angles(points, neighbours):
    p1, _, _, n, centre, radius = _neighbourhood(points, neighbours)
    h = jnp.sum((points - p1) * n, axis=-1)
    to_c = points - centre
    return jnp.arctan2(2.0 * radius * h, radius * radius - jnp.sum(to_c * to_c, axis=-1))


def _metric(points, neighbours):
    p1, p2, p3, n, _, _ = _neighbourhood(points, neighbours)
    f = points - jnp.sum((points - p1) * n, axis=-1, keepdims=True) * n

    def area(a, b, c):
        return jnp.sum(jnp.cross(b - a, c - a) * n, axis=-1)

    total = area(p1, p2, p3)
    eps = jnp.stack([area(f, p2, p3), area(p1, f, p3), area(p1, p2, f)], axis=-1)
    return _safe_div(eps, total[:, None])


def _height(radius, dist, angle):
    """Delingette's `L(r, d, Φ)` in the `tan`-free form of the module docstring."""
    a = radius * radius - dist * dist
    s, c = jnp.sin(angle), jnp.cos(angle)
    root = jnp.sqrt(jnp.maximum(radius * radius * c * c + a * s * s, 0.0))
    return _safe_div(a * s, root + radius * c)


def _target_points(points, neighbours, target_angles, target_eps):
    p1, p2, p3, n, centre, radius = _neighbourhood(points, neighbours)
    eps = jnp.broadcast_to(target_eps, points.shape)
    foot = eps[:, 0:1] * p1 + eps[:, 1:2] * p2 + eps[:, 2:3] * p3
    dist = jnp.linalg.norm(foot - centre, axis=-1)
    return foot + _height(radius, dist, target_angles)[:, None] * n


def _internal_force(points, neighbours, target_angles, target_eps, alpha):
    return alpha * (_target_points(points, neighbours, target_angles, target_eps) - points)


# Compiled cores for the public (eager) entry points; the fitting loop calls the pure ones.
_angles_jit = jax.jit(_angles)
_metric_jit = jax.jit(_metric)
_internal_force_jit = jax.jit(_internal_force)


def _check_mesh_points(points, neighbours, name="points"):
    points = as_float_array(points, name)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"{name}: expected vertices of shape (V, 3), got {tuple(points.shape)}")
    check_finite(points, name)
    if isinstance(neighbours, SimplexTopology):
        if neighbours.neighbours.shape[0] != points.shape[0]:
            raise ValueError(
                f"{name}: expected {neighbours.neighbours.shape[0]} vertices, the topology's, "
                f"got shape {tuple(points.shape)}"
            )
        neighbours = neighbours.neighbours
    if not is_tracer(neighbours):
        nb = np.asarray(neighbours)
        if nb.ndim != 2 or nb.shape[1] != 3 or not np.issubdtype(nb.dtype, np.integer):
            raise ValueError(
                f"neighbours: expected an integer array of shape (V, 3), got {nb.dtype} "
                f"{nb.shape}"
            )
        if nb.shape[0] != points.shape[0]:
            raise ValueError(
                f"neighbours: expected {points.shape[0]} rows, one per vertex of {name}, "
                f"got {nb.shape[0]}"
            )
        if nb.size and (nb.min() < 0 or nb.max() >= points.shape[0]):
            raise ValueError(
                f"neighbours: expected indices in [0, {points.shape[0]}), got "
                f"[{nb.min()}, {nb.max()}]"
            )
        neighbours = jnp.asarray(nb, dtype=jnp.int32)
    return points.astype(jnp.float32), neighbours


def _check_per_vertex(x, name, shape):
    x = as_float_array(x, name)
    try:
        x = jnp.broadcast_to(x, shape)
    except ValueError:
        raise ValueError(
            f"{name}: expected a scalar or an array broadcastable to {shape}, got shape "
            f"{tuple(x.shape)}"
        ) from None
    check_finite(x, name)
    return x.astype(jnp.float32)


def simplex_angles(points: ArrayIn, neighbours: ArrayIn) -> Float[Array, " V"]:
    """The simplex angle `φ_i` of every vertex (Heap 1998, §6.2.4, Fig. 6.2; Delingette 1994).

    `φ = atan2(2 r h, r² - |P - C|²) ∈ (-π, π]` (module docstring): `sin φ = (r/R) sign(h)`,
    `cos φ = ± sqrt(R² - r²)/R`, positive where the surface bulges outwards, 0 where flat.
    Invariant to scale, rotation and translation, to moving the neighbours round their circle
    and to moving `P` on the circumsphere (within its cap). Pure JAX.

    **Arguments:**
    - `points`: `(V, 3)` vertex positions.
    - `neighbours`: `(V, 3)` int neighbour indices (or a `SimplexTopology`).

    **Returns:** `(V,)` angles in radians.
    """
    points, neighbours = _check_mesh_points(points, neighbours)
    return _angles_jit(points, neighbours)


def metric_parameters(points: ArrayIn, neighbours: ArrayIn) -> Float[Array, "V 3"]:
    """The metric parameters `ε1, ε2, ε3` of every vertex: the barycentric coordinates of its
    projection on its neighbours' plane (Delingette 1994; Heap 1998, §6.2.4).

    **Arguments:**
    - `points`: `(V, 3)` vertex positions.
    - `neighbours`: `(V, 3)` int neighbour indices (or a `SimplexTopology`).

    **Returns:** `(V, 3)`, each row summing to 1 (all 1/3 when `F` is the neighbours'
    centroid).
    """
    points, neighbours = _check_mesh_points(points, neighbours)
    return _metric_jit(points, neighbours)


def internal_force(
    points: ArrayIn,
    neighbours: ArrayIn,
    target_angles: ArrayIn = 0.0,
    target_eps: ArrayIn = 1.0 / 3.0,
    alpha: float = 1.0,
) -> Float[Array, "V 3"]:
    """Delingette's internal (regularising) force, `F_int = α (P̃ - P)` (Heap 1998, §6.2.4).

    `P̃ = Σ ε̃_j P_j + L(r, d̃, Φ) n`, `d̃ = |Σ ε̃_j P_j - C|`: the point over the current
    neighbours with metric parameters `ε̃` and simplex angle `Φ` (module docstring). With
    `ε̃_j = 1/3` the vertex is drawn to be equidistant from its neighbours; `Φ = 0` for every
    vertex is the maximum-continuity (smoothness) constraint, `Φ_i = φ_i^t` keeps the shape at
    time `t` ("∀i Φ_i = 0" vs "Φ_i = φ_i^t"). Pure JAX.

    **Arguments:**
    - `points`: `(V, 3)` vertex positions.
    - `neighbours`: `(V, 3)` int neighbour indices (or a `SimplexTopology`).
    - `target_angles`: `Φ`, a scalar or `(V,)`, radians.
    - `target_eps`: `ε̃`, a scalar (1/3), `(3,)` or `(V, 3)`.
    - `alpha`: the force's gain `α >= 0` (1 moves every vertex onto `P̃` in one step).

    **Returns:** `(V, 3)` forces.
    """
    points, neighbours = _check_mesh_points(points, neighbours)
    v = points.shape[0]
    target_angles = _check_per_vertex(target_angles, "target_angles", (v,))
    target_eps = _check_per_vertex(target_eps, "target_eps", (v, 3))
    alpha = check_positive_float(alpha, "alpha", allow_zero=True)
    return _internal_force_jit(
        points, neighbours, target_angles, target_eps, jnp.float32(alpha)
    )


def _step(points, previous, forces, damping):
    return points + forces + (1.0 - damping) * (points - previous)


def simplex_step(
    points: ArrayIn, previous: ArrayIn, forces: ArrayIn, damping: float
) -> Float[Array, "V 3"]:
    """One damped Newtonian step, `P^{t+1} = P^t + F + (1 - γ)(P^t - P^{t-1})` (Heap 1998,
    eq. 6.2, with unit masses and `F = F_int + F_ext`).

    **Arguments:**
    - `points`: `(V, 3)` `P^t`.
    - `previous`: `(V, 3)` `P^{t-1}`.
    - `forces`: `(V, 3)` the total force on every vertex.
    - `damping`: `γ` in `[0, 1]` (1: no momentum).

    **Returns:** `(V, 3)` `P^{t+1}`.
    """
    out = []
    for name, x in (("points", points), ("previous", previous), ("forces", forces)):
        x = as_float_array(x, name)
        if x.ndim != 2 or x.shape[1] != 3:
            raise ValueError(f"{name}: expected shape (V, 3), got {tuple(x.shape)}")
        if out and x.shape != out[0].shape:
            raise ValueError(
                f"{name}: expected shape {tuple(out[0].shape)} like points, got "
                f"{tuple(x.shape)}"
            )
        check_finite(x, name)
        out.append(x.astype(jnp.float32))
    damping = check_positive_float(damping, "damping", allow_zero=True)
    if damping > 1.0:
        raise ValueError(f"damping: expected a number in [0, 1], got {damping!r}")
    return _step_jit(*out, jnp.float32(damping))


def _volume(points, triangles):
    p0, p1, p2 = points[triangles[:, 0]], points[triangles[:, 1]], points[triangles[:, 2]]
    return jnp.sum(p0 * jnp.cross(p1, p2)) / 6.0


def _mean_edge(points, neighbours):
    return jnp.mean(jnp.linalg.norm(points[:, None, :] - points[neighbours], axis=-1))


_step_jit = jax.jit(_step)
_volume_jit = jax.jit(_volume)
_mean_edge_jit = jax.jit(_mean_edge)


def mesh_volume(points: ArrayIn, topology: SimplexTopology) -> Float[Array, ""]:
    """The volume a closed mesh encloses, by the divergence theorem over its triangles:
    `V = (1/6) Σ_t p0 · (p1 × p2)` (outward counter-clockwise triangles give `V > 0`).

    **Arguments:**
    - `points`: `(V, 3)` vertex positions.
    - `topology`: the mesh's `SimplexTopology` (its fan `triangles`).

    **Returns:** scalar volume (cubic voxels).
    """
    points, _ = _check_mesh_points(points, topology)
    return _volume_jit(points, topology.triangles)


def mean_edge_length(points: ArrayIn, topology: SimplexTopology) -> Float[Array, ""]:
    """The mean length of the mesh's edges (every edge counted once: each appears twice in the
    `(V, 3)` neighbour table, so the mean over that table is the mean over edges).

    **Arguments:**
    - `points`: `(V, 3)` vertex positions.
    - `topology`: the mesh's `SimplexTopology`.

    **Returns:** scalar length.
    """
    points, neighbours = _check_mesh_points(points, topology)
    return _mean_edge_jit(points, neighbours)
