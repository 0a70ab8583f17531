r"""The weighted least-squares update of a posed 3D PDM from suggested landmark movements
(Heap 1998, §6.3.2, eqs 6.6-6.18).

Given the posed model `X_i = s R x_i + u` (eq 6.5, `x = x̄ + P b`, eq 6.4), suggested
movements `dX_i` and weights, find `u' = u + du`, `s' = s ds`, `R' = dR R`, `b' = b + db`
minimising `Σ_i W_i |X_i + dX_i - X'_i|²` (eq 6.6), one step at a time as the thesis does:

1. **Translation** (eq 6.8): `du = Σ W_i dX_i / Σ W_i` with the weight *vector*
   `W_i = (W_i, W_i, 0)` element-wise in the view frame. Written frame-free, each landmark
   carries a `3x3` weight matrix `M_i = Qᵀ diag(a_i, b_i, 0) Q` (`Q` the rotation of the view
   its evidence came from; `a_i = b_i = W_i`, or eq 6.15's `W_i |n_x|`, `W_i |n_y|`), and
   `du = (Σ M_i)⁺ Σ M_i dX_i`: for one identity view exactly eq 6.8, and for a stereo pair
   the combination of both views' evidence. The pseudo-inverse leaves what no view observes
   (one view: the depth of `u`) unchanged: `du_z = 0` there.
2. **Scale** (eq 6.9), read as a *ratio*: `ds = √(Σ W_i |c_i|² / Σ W_i |a_i|²)`, `s' = s ds`,
   with `a_i = X_i - u_W`, `c_i = X_i + dX_i - (u_W + du)`.
3. **Rotation** (eqs 6.10-6.12, weighted Arun): `H = Σ W_i a_i c_iᵀ = U Λ Vᵀ`,
   `dR = V diag(1, 1, det(V Uᵀ)) Uᵀ` (the sign fix keeps `dR` a proper rotation when the
   best orthogonal fit would be a reflection).

   Scale and rotation are taken about the weighted centroid `u_W = u + (Σ M_i)⁺ Σ M_i (X_i - u)`
   of the landmarks with evidence (as Arun's method requires for an exact solution; the
   thesis writes the model origin `u`, the same point when evidence surrounds it evenly), so
   `X' = ds dR (X - u_W) + u_W + du`, i.e. `u' = u_W + du + ds dR (u - u_W)`. In the
   unobserved direction `u_W` keeps `u`'s depth, so rotation does not move it.
4. **Residual into the model frame** (eq 6.13): `dx_i = R'ᵀ (X_i + dX_i - u') / s' - x_i`, the
   part of each movement the new pose does not explain.
5. **Shape** (eq 6.14): `db` minimising `Σ_i (dx_i - P_i db)ᵀ Wb_i (dx_i - P_i db)`, `Wb_i =
   W_i I` (the thesis's `W = diag(W_1, W_1, W_1, ...)`) or, with directional weights,
   eq 6.18's `diag(W_i |n_x|, W_i |n_y|, 0)` in the view frame, rotated into the model frame.
   `"diagonal"` solves one mode at a time as eq 6.14 (`db_j = p_jᵀ W dx / p_jᵀ W p_j`);
   `"exact"` the `t x t` normal equations with a tiny ridge. Then `b' = constrain(b + db)`.

**Directional weights** (eqs 6.15-6.18). We use the unit direction `n̂_i` of `dX_i` (the
projected normal along which the edge was sought, so it is defined even where `dX_i = 0`)
in place of `dX_i`: `W_u,i = W_i (|n_x|, |n_y|, 0)`, `W_s,i = W_i |n̂_i · â_i|`,
`W_R,i = √(W_i² - W_s,i²)`, `W_b = diag(W_i |n_x|, W_i |n_y|, 0)`. As printed, eq 6.16 has
units of `W x length` while eq 6.17 subtracts it from `W²`; with unit directions every
weight has the units of `W`, and `W_s² + W_R² = W²`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._validation import ArrayIn, check_points, check_weights
from ..geometry import Similarity3D


def _safe_div(num, den):
    ok = den > 0
    return jnp.where(ok, num / jnp.where(ok, den, 1.0), 0.0)


def _pinv_psd(a: Array, rel: float = 1e-5) -> Array:
    """Pseudo-inverse of a symmetric positive semi-definite `3x3` matrix."""
    vals, vecs = jnp.linalg.eigh(a)
    tol = rel * jnp.max(jnp.abs(vals))
    inv = jnp.where(vals > tol, 1.0 / jnp.where(vals > tol, vals, 1.0), 0.0)
    return (vecs * inv) @ vecs.T


def _det3(m: Array) -> Array:
    return jnp.dot(m[0], jnp.cross(m[1], m[2]))


def arun_rotation(h: Float[Array, "3 3"]) -> Float[Array, "3 3"]:
    """`dR = V diag(1, 1, det(V Uᵀ)) Uᵀ` from `H = U Λ Vᵀ` (eqs 6.11-6.12), identity for a
    zero `H` (no evidence)."""
    u, _, vt = jnp.linalg.svd(h)
    v = vt.T
    sign = jnp.sign(_det3(v) * _det3(u))
    sign = jnp.where(sign == 0, 1.0, sign)
    fix = jnp.stack([jnp.ones_like(sign), jnp.ones_like(sign), sign])
    rot = (v * fix) @ u.T
    return jnp.where(jnp.any(h != 0), rot, jnp.eye(3, dtype=h.dtype))


def rigid_increment(X, dX, u, M, w_s, w_r, *, fixed_scale=False):
    """Eqs 6.8-6.12 with matrix translation weights: `(centre u_W, du, ds, dR)`.

    `X`, `dX` `(N, 3)`; `u` `(3,)`; `M` `(N, 3, 3)` translation weight matrices; `w_s`,
    `w_r` `(N,)` scale and rotation weights. Pure, no checks. `w_s` may be a callable of the
    centred points `a` returning `(w_s, w_r)` (the directional eq 6.16 needs the centre
    first). `fixed_scale` may be a traced bool.
    """
    A = jnp.sum(M, axis=0)
    A_inv = _pinv_psd(A)
    centre = u + A_inv @ jnp.einsum("nij,nj->i", M, X - u)
    du = A_inv @ jnp.einsum("nij,nj->i", M, dX)
    a = X - centre
    c = X + dX - (centre + du)
    if callable(w_s):
        w_s, w_r = w_s(a)
    ratio2 = _safe_div(jnp.sum(w_s * jnp.sum(c * c, -1)), jnp.sum(w_s * jnp.sum(a * a, -1)))
    ds = jnp.where((ratio2 > 0) & jnp.logical_not(fixed_scale), jnp.sqrt(ratio2), 1.0)
    h = jnp.einsum("n,ni,nj->ij", w_r, a, c)  # eq 6.10
    return centre, du, ds, arun_rotation(h)


def apply_increment(pose: Similarity3D, centre, du, ds, dR) -> Similarity3D:
    """`X' = ds dR (X - centre) + centre + du` composed onto `X = s R x + u`."""
    u = pose.translation
    return Similarity3D(centre + du + ds * (dR @ (u - centre)), pose.scale * ds,
                        dR @ pose.rotation)


def directional_weights(W, directions, a):
    """Eqs 6.16-6.17 with unit directions: `(W_s, W_R)` from weights `(N,)`, unit movement
    directions `(N, 3)` and centred points `a` `(N, 3)`."""
    cos = _safe_div(jnp.abs(jnp.sum(directions * a, -1)), jnp.linalg.norm(a, axis=-1))
    w_s = W * jnp.minimum(cos, 1.0)
    w_r = jnp.sqrt(jnp.maximum(W * W - w_s * w_s, 0.0))
    return w_s, w_r


def shape_increment(model, b, x, dx, Wb, *, exact: bool = True):
    """Eq 6.14: `db` from model-frame residuals `dx` `(N, 3)` and model-frame weight matrices
    `Wb` `(N, 3, 3)`, through the model's Jacobian `∂x/∂b` (`P` for a PDM)."""
    J = jax.jacfwd(model.from_params)(b)  # (N, 3, t)
    WJ = jnp.einsum("nij,njt->nit", Wb, J)
    A = jnp.einsum("nis,nit->st", J, WJ)
    g = jnp.einsum("nit,ni->t", WJ, dx)
    diag = jnp.diagonal(A)
    if not exact:
        return _safe_div(g, diag)
    ridge = 1e-6 * jnp.mean(diag) + 1e-20
    return jnp.linalg.solve(A + ridge * jnp.eye(A.shape[0], dtype=A.dtype), g)


def model_update(model, pose: Similarity3D, b, dX, W, M, Wb, directions, *,
                 directional, fixed_scale, exact: bool):
    """Steps 1-5 of the module docstring. Pure, no checks.

    `dX` `(N, 3)` world movements; `W` `(N,)` weights; `M` `(N, 3, 3)` translation weight
    matrices; `Wb` `(N, 3, 3)` world-frame shape weight matrices; `directions` `(N, 3)` unit
    world directions of the movements. `directional` (eqs 6.16-6.17 for the scale and
    rotation weights) and `fixed_scale` may be traced bools: one compilation serves both
    settings. Returns `(pose', b')`.
    """
    x = model.from_params(b)
    X = pose.apply(x)
    def ws(a):
        w_s, w_r = directional_weights(W, directions, a)
        return jnp.where(directional, w_s, W), jnp.where(directional, w_r, W)

    centre, du, ds, dR = rigid_increment(X, dX, pose.translation, M, ws, None,
                                         fixed_scale=fixed_scale)
    new_pose = apply_increment(pose, centre, du, ds, dR)
    rot = new_pose.rotation
    # eq 6.13, taken into the model frame
    dx = ((X + dX - new_pose.translation) @ rot) / new_pose.scale - x
    Wb_model = jnp.einsum("ji,njk,kl->nil", rot, Wb, rot)  # Rᵀ Wb R
    db = shape_increment(model, b, x, dx, Wb_model, exact=exact)
    has = jnp.sum(W) > 0
    db = jnp.where(has, db, 0.0)
    return new_pose, model.constrain(b + db)


def weighted_arun(
    source: ArrayIn, target: ArrayIn, weights: ArrayIn | None = None, *,
    fixed_scale: bool = False,
) -> Similarity3D:
    """The weighted similarity mapping `source` onto `target`: Heap (1998), eqs 6.8-6.12.

    `du` is the weighted mean movement `Σ W_i (t_i - s_i) / Σ W_i` (eq 6.8), the scale the
    ratio of weighted spreads about the weighted centroids (eq 6.9), the rotation the weighted
    Arun SVD of `H = Σ W_i a_i c_iᵀ` (eqs 6.10-6.12, sign-fixed to a proper rotation). On
    noise-free correspondences `t_i = σ R s_i + τ` it recovers `σ, R, τ` exactly for any
    positive weights (the rotation also agrees with `jaxshape.geometry.estimate_similarity`;
    the scales differ only with noise: eq 6.9 is the symmetric ratio of spreads, Umeyama's
    the least-squares one).

    **Arguments:**
    - `source`, `target`: `(N, 3)` corresponding points, `N >= 3`.
    - `weights`: optional `(N,)` non-negative weights, not all zero (default uniform).
    - `fixed_scale`: hold the scale at 1 (§6.4).

    **Returns:** the `Similarity3D` `T` with `T(source_i) ≈ target_i`.
    """
    source = check_points(source, "source", rank=2, dims=(3,))
    target = check_points(target, "target", rank=2, dims=(3,), n_landmarks=source.shape[0])
    n = source.shape[0]
    if n < 3:
        raise ValueError(f"source: expected at least 3 points, got shape {tuple(source.shape)}")
    w = jnp.ones(n) if weights is None else check_weights(weights, "weights", n)
    return _weighted_arun(source.astype(jnp.float32), target.astype(jnp.float32),
                          w.astype(jnp.float32), bool(fixed_scale))


@jax.jit
def _arun_jit(source, target, w, fixed):
    m = w[:, None, None] * jnp.eye(3, dtype=w.dtype)
    centre, du, ds, dR = rigid_increment(source, target - source, jnp.zeros(3, source.dtype),
                                         m, w, w, fixed_scale=fixed)
    return apply_increment(Similarity3D(jnp.zeros(3), jnp.ones(()), jnp.eye(3)),
                           centre, du, ds, dR)


def _weighted_arun(source, target, w, fixed_scale: bool) -> Similarity3D:
    return _arun_jit(source, target, w, jnp.asarray(fixed_scale))
