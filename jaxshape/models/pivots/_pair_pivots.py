"""Local frames of rigid sets and the best pivot between every pair of them
(Heap 1998, §3.3.2.2, eqs 3.4-3.9), in one batched pass.

For sets `a` and `b` with local-to-global similarities `R_{g,e}: u -> A_{g,e} u + t_{g,e}`
(eq 3.4; `A = s Q`, `Q` a rotation), the pivot is the pair of local points `(u_a, u_b)` that
land closest together over the training set (eq 3.5):

    min Σ_e |A_{a,e} u_a + t_{a,e} - A_{b,e} u_b - t_{b,e}|².

This is linear least squares in `z = (u_a, u_b)` with per-example design `M_e = [A_a, -A_b]`
and target `t_b - t_a`, so `z` solves the normal equations `(Σ_e M_eᵀ M_e) z =
Σ_e M_eᵀ (t_{b,e} - t_{a,e})`. In 2D, `M_e`'s rows are `(p_a, -q_a, -p_b, q_b)` and
`(q_a, p_a, -q_b, -p_b)`: the thesis's eq 3.7 with `J_e = (p_a, -q_a, p_b, -q_b)`,
`K_e = (q_a, p_a, q_b, p_b)` is the same system with the `b` columns negated, so as printed
it returns `(u_a, v_a, -u_b, -v_b)`, and its inverse belongs outside the sum,
`(Σ_e J_eᵀJ_e + K_eᵀK_e)⁻¹ Σ_e (...)`.

The system is singular when the two frames never turn relative to each other (every point
is then as good; the angle criterion rejects such pairs) and, in 3D, along the axis of a
hinge: a hinge's relative rotations share an axis, every point of that line is an equally
good pivot, and the system has a null direction. We solve it through an eigendecomposition
(`_symmetric_eig`), dropping directions whose eigenvalue is below `rcond` times the
largest, i.e. we take the minimum-norm solution. Local coordinates are centred on each
set's mean centroid, so the minimum of `|u_a|² + |u_b|²` along the line of solutions is
the point of the hinge line nearest the two sets' centroids (the sum of squared distances
to two points is least at the projection of their midpoint).

The angle between two frames is the rotation `Q_a,eᵀ Q_b,e`; its spread is the RMS angle of
each example's relative rotation from their mean rotation (in 2D, the s.d. of the angle
between the frames; in 3D, of the rotation angle about whatever axis).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

from ...geometry import procrustes

#: Convergence of the per-set alignments: the RMS movement of the unit-size mean, and an
#: iteration cap. Under `vmap` every set iterates until the slowest converges, and float32
#: rarely reaches `procrustes`'s default 1e-6, so the default would run all 100 iterations;
#: 1e-5 of a set's size is far below landmark noise.
GPA_TOL = 1e-5
GPA_MAX_ITER = 20


class PairPivots(eqx.Module):
    """Every pair of sets `(a, b)`: its pivot and the three acceptance statistics.

    - `pivot`: `(G, G, E, d)` the pivot of each example in global coordinates (eq 3.8).
    - `variability`: `(G, G)` `V_ab`, the mean separation of the two estimates (eq 3.9), px.
    - `angle_sd_deg`: `(G, G)` the RMS deviation of the relative rotation of the two frames
      from its mean, degrees (in 2D the s.d. of the angle between the frames).
    - `size_ratio_dev`: `(G, G)` s.d. / mean of the ratio of the two frames' scales.
    """

    pivot: Float[Array, "G G E d"]
    variability: Float[Array, "G G"]
    angle_sd_deg: Float[Array, "G G"]
    size_ratio_dev: Float[Array, "G G"]


def set_frames(shapes, masks):
    """Local-to-global frames `R_{g,e}` of every set in every example (eq 3.4): the inverse
    of the least-squares similarity that aligns the set's landmarks onto their mean
    (generalised Procrustes over the set's landmarks alone, `masks` as weights).

    **Returns:** `(A, t)`, `A` `(G, E, d, d)` the linear parts `s Q`, `t` `(G, E, d)`.
    """

    def one(w):
        poses = procrustes(shapes, w, tangent=False, tol=GPA_TOL, max_iter=GPA_MAX_ITER).poses
        inverse = jax.vmap(lambda p: p.inverse())(poses)
        return jax.vmap(lambda p: (p.matrix, p.translation))(inverse)

    return jax.vmap(one)(masks)


def _det(m):
    """Determinant of `(..., d, d)` matrices, `d` in {2, 3}, in closed form."""
    if m.shape[-1] == 2:
        return m[..., 0, 0] * m[..., 1, 1] - m[..., 0, 1] * m[..., 1, 0]
    return jnp.sum(m[..., 0, :] * jnp.cross(m[..., 1, :], m[..., 2, :]), axis=-1)


def _project_rotation(m):
    """The nearest rotation to `m`: in 2D the mean of rotations is a scaled rotation, so
    normalise it; in 3D the polar decomposition by SVD (det +1)."""
    if m.shape[-1] == 2:
        c, s = m[..., 0, 0] + m[..., 1, 1], m[..., 1, 0] - m[..., 0, 1]
        norm = jnp.maximum(jnp.hypot(c, s), 1e-30)
        c, s = c / norm, s / norm
        return jnp.stack([jnp.stack([c, -s], -1), jnp.stack([s, c], -1)], -2)
    u, _, vt = jnp.linalg.svd(m)
    fix = jnp.ones(3).at[-1].set(jnp.where(_det(u @ vt) < 0, -1.0, 1.0))
    return (u * fix) @ vt


def _symmetric_eig(a, sweeps: int = 10):
    """Eigenvalues (ascending) and eigenvectors (columns) of small symmetric matrices
    `(..., n, n)` by cyclic Jacobi rotations, in plain JAX operations.

    `jnp.linalg.eigh` would do, but it calls LAPACK, and on CPU batched LAPACK calls inside
    large vmapped graphs have been seen to wedge XLA's thread pool (the Fig 3.11 sweep hung
    that way, all threads parked, at random); the normal equations here are only 4 x 4 or
    6 x 6, and ten sweeps reach float32 precision. One rotation per loop step, the pair
    `(p, q)` picked by one-hot vectors, keeps the compiled loop small."""
    n = a.shape[-1]
    unit = jnp.eye(n, dtype=a.dtype)
    pairs = jnp.asarray([(p, q) for p in range(n - 1) for q in range(p + 1, n)])

    def rotate(k, carry):
        a, v = carry
        e_p, e_q = unit[pairs[k % len(pairs), 0]], unit[pairs[k % len(pairs), 1]]
        # the rotation J (J_pp = J_qq = c, J_pq = s, J_qp = -s) that zeroes a_pq, applied as
        # A <- Jᵀ A J and V <- V J to the two rows and columns it touches
        col_p, col_q = a @ e_p, a @ e_q
        a_pp, a_qq, a_pq = col_p @ e_p, col_q @ e_q, col_q @ e_p
        theta = 0.5 * jnp.arctan2(2.0 * a_pq, a_qq - a_pp)
        c, s = jnp.cos(theta)[..., None], jnp.sin(theta)[..., None]
        a = a + ((c - 1.0) * col_p - s * col_q)[..., :, None] * e_p \
            + (s * col_p + (c - 1.0) * col_q)[..., :, None] * e_q
        row_p, row_q = e_p @ a, e_q @ a
        a = a + e_p[:, None] * ((c - 1.0) * row_p - s * row_q)[..., None, :] \
            + e_q[:, None] * (s * row_p + (c - 1.0) * row_q)[..., None, :]
        vp, vq = v @ e_p, v @ e_q
        v = v + ((c - 1.0) * vp - s * vq)[..., :, None] * e_p \
            + (s * vp + (c - 1.0) * vq)[..., :, None] * e_q
        return a, v

    eye = jnp.broadcast_to(unit, a.shape)
    a, v = jax.lax.fori_loop(0, sweeps * len(pairs), rotate, (a, eye))
    w = jnp.diagonal(a, axis1=-2, axis2=-1)
    order = jnp.argsort(w, axis=-1)
    return (jnp.take_along_axis(w, order, axis=-1),
            jnp.take_along_axis(v, order[..., None, :], axis=-1))


def _rotation_angle(r):
    if r.shape[-1] == 2:
        return jnp.arctan2(r[..., 1, 0] - r[..., 0, 1], r[..., 0, 0] + r[..., 1, 1])
    v = jnp.stack([r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0],
                   r[..., 1, 0] - r[..., 0, 1]], axis=-1)
    trace = r[..., 0, 0] + r[..., 1, 1] + r[..., 2, 2]
    return jnp.arctan2(jnp.linalg.norm(v, axis=-1), trace - 1.0)


def _relative_rotation_sd(q):
    """`(G, G)` RMS angle of `Q_a,eᵀ Q_b,e` about its mean rotation, radians."""
    rel = jnp.einsum("aeji,bejk->abeik", q, q)
    mean = jax.vmap(jax.vmap(_project_rotation))(jnp.mean(rel, axis=2))
    dev = jnp.einsum("abji,abejk->abeik", mean, rel)
    return jnp.sqrt(jnp.mean(_rotation_angle(dev) ** 2, axis=2))


def pair_pivots(shapes: Float[Array, "E N d"], masks: Bool[Array, "G N"] | Float[Array, "G N"],
                rcond: float) -> PairPivots:
    """The pivot between every pair of sets, solved all at once (eqs 3.4-3.9; see the module
    docstring for the least-squares problem and its regularisation). Pure; jit- and
    vmap-able; not validated.

    **Arguments:**
    - `shapes`: `(E, N, d)` training shapes (any frame: the result is in the same one).
    - `masks`: `(G, N)` membership of each set, used as alignment weights.
    - `rcond`: relative eigenvalue cut-off of the normal equations.
    """
    d = shapes.shape[-1]
    origin = jnp.mean(shapes, axis=(0, 1))
    a_mat, t = set_frames(shapes - origin, masks.astype(shapes.dtype))
    scale = jnp.sqrt(jnp.abs(_det(a_mat))) if d == 2 else jnp.cbrt(_det(a_mat))
    q = a_mat / scale[..., None, None]

    s = jnp.einsum("geij,geik->gjk", a_mat, a_mat)                  # Σ_e A_gᵀ A_g
    c = jnp.einsum("aeij,beik->abjk", a_mat, a_mat)                 # Σ_e A_aᵀ A_b
    delta = t[None, :] - t[:, None]                                 # [a, b] = t_b - t_a
    g1 = jnp.einsum("aeji,abej->abi", a_mat, delta)
    g2 = -jnp.einsum("beji,abej->abi", a_mat, delta)
    n_sets = s.shape[0]
    s_a = jnp.broadcast_to(s[:, None], (n_sets, n_sets, d, d))
    s_b = jnp.broadcast_to(s[None, :], (n_sets, n_sets, d, d))
    h = jnp.concatenate([jnp.concatenate([s_a, -c], axis=-1),
                         jnp.concatenate([-jnp.swapaxes(c, -1, -2), s_b], axis=-1)], axis=-2)
    g = jnp.concatenate([g1, g2], axis=-1)
    w, v = _symmetric_eig(h)
    keep = w > rcond * w[..., -1:]
    inv = jnp.where(keep, 1.0 / jnp.where(keep, w, 1.0), 0.0)
    z = jnp.einsum("abij,abj->abi", v, inv * jnp.einsum("abji,abj->abi", v, g))
    u_a, u_b = z[..., :d], z[..., d:]

    global_a = jnp.einsum("aeij,abj->abei", a_mat, u_a) + t[:, None]
    global_b = jnp.einsum("beij,abj->abei", a_mat, u_b) + t[None, :]
    pivot = 0.5 * (global_a + global_b) + origin                    # eq 3.8
    variability = jnp.mean(jnp.linalg.norm(global_b - global_a, axis=-1), axis=-1)  # eq 3.9
    ratio = scale[:, None] / scale[None, :]
    ratio_dev = jnp.std(ratio, axis=-1) / jnp.mean(ratio, axis=-1)
    angle_sd = jnp.rad2deg(_relative_rotation_sd(q))
    return PairPivots(pivot, variability, angle_sd, ratio_dev)
