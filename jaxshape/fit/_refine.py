r"""Gradient-based pose-and-shape refinement of a shape model against an image, with optimistix.

Where the ASM (Heap 1998, §2.2.3) alternates "move each landmark to its edge" with "project
onto the model", refinement optimises pose and shape jointly, from one start (`refine`) or
many at once (`refine_many`, one compiled `vmap`). Two energies, both in `n_outer` rounds:

- `"fitness"`: the smooth contour fitness (`image.smooth_fitness`, the soft-max version of
  the fitness of §2.2.4) plus a Gaussian shape prior, minimised by BFGS or nonlinear CG.
  That fitness ripples with sub-pixel position (it takes the best of discrete samples along
  each normal of a bilinear, hence creased, edge image), so a solve from a few pixels away
  stalls in a ripple 1-3 px short. The rounds are therefore a continuation, coarse to fine
  as in multi-resolution search: round `r` minimises the energy on the edge image blurred by
  a Gaussian of s.d. `β_r = (L/4) 2^{-r}` px (`L` the normals' half-length), the last on the
  edge image itself. `spacing=0.5` (twice the samples) halves the ripple. The fitness sees
  landmarks only across the contour: a shape mode that slides them along it is weakly
  determined (measured on a hybrid egg model: contour within 0.5 px, landmarks 2.4 px
  off), where least squares, on the same image, gets the landmarks to 0.1 px.
- `"least_squares"`: each round finds the strongest edge along every landmark's normal (the
  ASM's suggested movements, Fig. 2.3), then fits pose and shape to those targets by robust
  point-to-line least squares (Levenberg-Marquardt or Gauss-Newton).

**Parameters.** Both optimise `y = (t_x, t_y, log s, θ, z)`, `z = b / σ_b` (`σ_b =
model.param_sd`): the log keeps `s > 0` and whitening makes the prior isotropic. Each round's
solver sees `u = D ⊙ (y - y_r)` from `u = 0`, where `D_k² = m_k² + [k ≥ 4] prior/N` and
`m_k` is the RMS landmark displacement (px) per unit of `y_k` at `y_r` (from the Jacobian of
the instance): every coordinate is in pixels, so `rtol`, `atol` are too, and a mode that
barely moves the landmarks is scaled by the prior's curvature instead.

**Scaling of the two energies.** With `N` landmarks and proximity s.d. `σ` (`sigma`), near a
fit a landmark `d_i` px off its edge scores about `f_i ≈ S (1 - d_i²/2σ²)`, so
`Nσ²(1 - F) ≈ ½ Σ d_i²` (for full-strength edges): the data term of a Gaussian likelihood
with 1 px noise along the normals. The fitness energy `-F + prior |z|² / (2Nσ²)` is thus
`1/(Nσ²)` times a negative log-posterior with the standard Gaussian prior `½|z|²` on the
shape (gentle: a 3 s.d. shape costs `4.5 prior / (Nσ²)`, 0.0075 of fitness at `N = 24`, `σ =
5`), and the least-squares energy `½ Σ w_i ρ(r_i) + ½ prior |z|²` (px²) is the same
posterior with a robust loss, so `prior` means the same in both. BFGS is handed `σ² E`,
whose curvature is about 1 per px², so that its first (unscaled gradient) step is sensible.
After every round `b` is moved into the valid shape region (`model.constrain`).
"""

from __future__ import annotations

import inspect

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, Bool, Float, Int

from .._validation import check_positive_float, check_positive_int
from ..geometry import Similarity2D
from ..geometry.internal import check_similarity2d
from ..image import ContourMeasure
from ..image.internal import (
    PackedImage,
    as_packed,
    check_image,
    check_measure,
    edge_image,
    fitness_impl,
    margin_for,
    strongest_edges_packed,
)
from ..models.internal import check_model, check_params

_SOLVERS = {"fitness": ("bfgs", "nonlinear_cg"),
            "least_squares": ("levenberg_marquardt", "gauss_newton")}
_SETTLED = 0.1  # "least_squares" has converged when its last round moves < 0.1 sample RMS


class RefineResult(eqx.Module):
    """The outcome of `refine` (every leaf has a leading axis `P` from `refine_many`).

    **Fields:**
    - `pose`: the fitted `Similarity2D`.
    - `b`: `(t,)` the fitted shape parameters, after `model.constrain`.
    - `shape`: `(N, 2)` the instance `model.instance(b, pose)`, image frame.
    - `fitness`: the (hard) contour fitness `image.fitness` of `shape` on `edges`.
    - `energy`: the last round's energy at the returned pose and `b`: `E` (not `σ² E`) on
      the unblurred edge image for `"fitness"`; `½ Σ w_i ρ(r_i) + ½ prior |z|²` (px²) for
      `"least_squares"`.
    - `n_steps`: solver steps taken, summed over the rounds (each at most `n_steps`).
    - `converged`: whether the last round's solve met its tolerances within `n_steps`, and
      for `"least_squares"` also moved the landmarks by at most 0.1 `spacing` RMS (the
      targets have settled).
    """

    pose: Similarity2D
    b: Float[Array, "*P t"]
    shape: Float[Array, "*P N 2"]
    fitness: Float[Array, "*P"]
    energy: Float[Array, "*P"]
    n_steps: Int[Array, "*P"]
    converged: Bool[Array, "*P"]


class _Options(eqx.Module):  # the solver's static settings; the measurement is `measure`
    energy: str = eqx.field(static=True)
    solver: str = eqx.field(static=True)
    n_steps: int = eqx.field(static=True)
    n_outer: int = eqx.field(static=True)
    rtol: float = eqx.field(static=True)
    atol: float = eqx.field(static=True)


def _split(model, y):
    """`y = (t, log s, θ, z)` -> `(pose, b)`."""
    sd = model.param_sd.astype(jnp.float32)
    b = y[4:] * jnp.where(sd > 0, sd, 1.0)
    return Similarity2D(y[:2], jnp.exp(y[2]), y[3]), b


def _instance(model, y):
    pose, b = _split(model, y)
    return model.instance(b, pose).astype(jnp.float32)


def _scales(model, y, prior):
    """`D_k = √(m_k² + [k ≥ 4] prior / N)`, `m_k` the RMS landmark displacement (px) per unit
    of `y_k` at `y`: pixels, except that a mode that barely moves the landmarks is scaled by
    the prior's curvature instead (so it cannot make the problem ill-conditioned)."""
    jac = jax.jacfwd(lambda v: _instance(model, v).reshape(-1))(y)
    n = jac.shape[0] // 2
    ms = jnp.sum(jac * jac, axis=0) / n
    ms = ms + jnp.where(jnp.arange(y.shape[0]) >= 4, prior / n, 0.0)
    return jnp.where(ms > 1e-12, jnp.sqrt(ms), 1.0)


def _fitness_energy(y, model, measure, edges, sigma, temperature, prior):
    r"""$E(y) = -F_\tau(\mathbf{X}(y)) + \frac{\text{prior}}{2N\sigma^2}|z|^2$ (packed edges)."""
    x = _instance(model, y)
    f = fitness_impl(edges, x, sigma, temperature, closed=measure.closed,
                     n_samples=measure.n_samples, spacing=measure.spacing, smooth=True,
                     parts=measure.parts)
    return -f + 0.5 * prior * jnp.sum(y[4:] ** 2) / (x.shape[0] * sigma * sigma)


def _cauchy(r, c):
    """`r √(c² log(1 + r²/c²) / r²)`, so that `½ r̃² = ½ c² log(1 + r²/c²)`: the Cauchy loss
    of scale `c` (Triggs et al. 2000's square-root form, smooth at 0)."""
    q = jnp.square(r / c)
    big = q > 1e-6
    return r * jnp.sqrt(jnp.where(big, jnp.log1p(q) / jnp.where(big, q, 1.0), 1.0 - 0.5 * q))


def _ls_residuals(y, model, normals, targets, w, sigma, prior):
    x = _instance(model, y)
    r = jnp.sum(normals * (x - targets), axis=-1)  # point-to-line distance, px
    return jnp.concatenate([jnp.sqrt(w) * _cauchy(r, sigma), jnp.sqrt(prior) * y[4:]])


def _constrain(model, y):
    sd = model.param_sd.astype(jnp.float32)
    safe = jnp.where(sd > 0, sd, 1.0)
    return y.at[4:].set(model.constrain(y[4:] * safe).astype(jnp.float32) / safe)


def _solver(opts):
    name, rtol, atol = opts.solver, opts.rtol, opts.atol
    if name == "bfgs":
        return optx.BFGS(rtol, atol)
    if name == "nonlinear_cg":
        return optx.NonlinearCG(rtol, atol)
    if name == "levenberg_marquardt":
        return optx.LevenbergMarquardt(rtol, atol)
    return optx.GaussNewton(rtol, atol)


def _continuation(edges, measure, opts):
    """The fitness energy's edge images, one per round, packed: `S` blurred by a Gaussian of
    s.d. `β_r = (L/4) 2^{-r}` px in round `r` (in one FFT, on `S` padded by replicating its
    border), and `S` itself in the last round."""
    betas = np.asarray([measure.half_length / 4 / 2**r for r in range(opts.n_outer - 1)],
                       np.float32)
    margin = margin_for(measure.n_samples, measure.spacing)
    images = edges[None]
    if betas.size:
        pad = int(np.ceil(3 * betas[0]))
        padded = jnp.pad(edges, pad, mode="edge")
        ky = np.fft.fftfreq(padded.shape[0])[:, None]
        kx = np.fft.rfftfreq(padded.shape[1])[None, :]
        gain = np.exp(-2 * np.pi**2 * betas[:, None, None] ** 2 * (kx**2 + ky**2))
        spectrum = jnp.fft.rfft2(padded)[None] * jnp.asarray(gain, jnp.complex64)
        blurred = jnp.fft.irfft2(spectrum, s=padded.shape).astype(jnp.float32)
        height, width = edges.shape
        images = jnp.concatenate([blurred[:, pad:pad + height, pad:pad + width], images])
    return jax.vmap(lambda s: as_packed(s, margin).pixels)(images)


def _refine_one(y0, model, measure, grey, edges, blurred, sigma, temperature, prior, opts):
    solver = _solver(opts)

    def fitness_round(y, pixels):
        packed = PackedImage(pixels, edges.height, edges.width, edges.margin)
        scale = _scales(model, y, prior)

        def objective(u, _):  # σ² E: curvature ~1 per px², so BFGS's first step is sensible
            return sigma * sigma * _fitness_energy(y + u / scale, model, measure, packed, sigma,
                                                   temperature, prior)

        sol = optx.minimise(objective, solver, jnp.zeros_like(y), max_steps=opts.n_steps,
                            throw=False)
        return y + sol.value / scale, sol

    def ls_round(y, _):
        x = _instance(model, y)
        normals = measure.normals(x)  # fixed for the round: point-to-line
        ev = strongest_edges_packed(grey, x, normals, measure.n_samples, measure.spacing,
                                    jnp.float32(measure.min_strength), polarity=measure.polarity)
        w = jnp.minimum(ev.weight / (measure.full_strength * measure.spacing), 1.0)
        targets = x + ev.movement
        scale = _scales(model, y, prior)

        def residuals(u, _):
            return _ls_residuals(y + u / scale, model, normals, targets, w, sigma, prior)

        sol = optx.least_squares(residuals, solver, jnp.zeros_like(y), max_steps=opts.n_steps,
                                 throw=False)
        return y + sol.value / scale, sol, (normals, targets, w)

    def round_(carry, pixels):
        y, steps, _, _ = carry
        if opts.energy == "fitness":
            y_new, sol = fitness_round(y, pixels)
            y_new = _constrain(model, y_new)
            energy = _fitness_energy(y_new, model, measure, edges, sigma, temperature, prior)
        else:
            y_new, sol, problem = ls_round(y, pixels)
            y_new = _constrain(model, y_new)
            res = _ls_residuals(y_new, model, *problem, sigma, prior)
            energy = 0.5 * jnp.sum(res * res)
        ok = sol.result == optx.RESULTS.successful
        if opts.energy == "least_squares":  # and the targets have settled
            move = _instance(model, y_new) - _instance(model, y)
            ok = ok & (jnp.sqrt(jnp.mean(jnp.sum(move * move, -1)))
                       <= _SETTLED * measure.spacing)
        return (y_new, steps + sol.stats["num_steps"].astype(jnp.int32), ok, energy), None

    init = (y0, jnp.int32(0), jnp.bool_(False), jnp.float32(0.0))
    (y, steps, ok, energy), _ = jax.lax.scan(round_, init, blurred, length=opts.n_outer)
    pose, b = _split(model, y)
    shape = _instance(model, y)
    fit = fitness_impl(edges, shape, sigma, 1.0, closed=measure.closed,
                       n_samples=measure.n_samples, spacing=measure.spacing, smooth=False,
                       parts=measure.parts)
    return RefineResult(pose, b, shape, fit, energy, steps, ok)


@eqx.filter_jit
def _refine_core(model, measure, image, edges, pose, b, sigma, temperature, prior, opts,
                 batched):
    grey = as_packed(image.astype(jnp.float32))
    blurred = _continuation(edges, measure, opts) if opts.energy == "fitness" else None
    edges = as_packed(edges, margin_for(measure.n_samples, measure.spacing))
    sd = model.param_sd.astype(jnp.float32)

    def one(p, bb):
        y0 = jnp.concatenate([p.translation, jnp.log(p.scale)[None], p.angle[None],
                              bb / jnp.where(sd > 0, sd, 1.0)])
        return _refine_one(y0, model, measure, grey, edges, blurred, sigma, temperature, prior,
                           opts)

    return jax.vmap(one)(pose, b) if batched else one(pose, b)


def _prepare(model, image, pose, b, measure, energy, solver, n_steps, temperature, prior,
             rtol, atol, n_outer, edges, batch):
    check_model(model, 2, "image refinement")
    check_measure(measure, model.n_landmarks)
    image = check_image(image)
    if not isinstance(image, jax.Array | np.ndarray):
        raise ValueError("image: expected a plain (H, W) grey image, not a PackedImage")
    if energy not in _SOLVERS:
        raise ValueError(f"energy: expected one of {tuple(_SOLVERS)}, got {energy!r}")
    solver = _SOLVERS[energy][0] if solver is None else solver
    if solver not in _SOLVERS[energy]:
        raise ValueError(f"solver: expected one of {_SOLVERS[energy]} for energy={energy!r}, "
                         f"got {solver!r}")
    n_steps = check_positive_int(n_steps, "n_steps")
    n_outer = check_positive_int(n_outer, "n_outer")
    temperature = check_positive_float(temperature, "temperature")
    prior = check_positive_float(prior, "prior", allow_zero=True)
    rtol = check_positive_float(rtol, "rtol")
    atol = check_positive_float(atol, "atol")
    pose = check_similarity2d(pose, "poses" if batch else "pose", batch=batch)
    b = check_params(model, b, "bs" if batch else "b", pose.scale.shape)
    if edges is None:
        edges = edge_image(image, sigma=measure.smooth, full_strength=measure.full_strength)
    else:
        edges = check_image(edges, "edges")
        if getattr(edges, "shape", None) != image.shape:
            raise ValueError(f"edges: expected a plain edge image of the image's shape "
                             f"{tuple(image.shape)}, got {getattr(edges, 'shape', edges)}")
    opts = _Options(energy, solver, n_steps, n_outer, rtol, atol)
    dyn = [jnp.float32(v) for v in (measure.sigma, temperature, prior)]
    edges = jnp.asarray(edges, jnp.float32)
    return _refine_core(model, measure, jnp.asarray(image, jnp.float32), edges, pose, b, *dyn,
                        opts, batch)


def refine(model, image, pose, b=None, *, measure: ContourMeasure = ContourMeasure(),
           energy: str = "fitness", solver: str | None = None, n_steps: int = 50,
           temperature: float = 0.05, prior: float = 1.0, rtol: float = 1e-4,
           atol: float = 1e-4, n_outer: int = 5, edges=None) -> RefineResult:
    r"""Refine a model instance's pose and shape against an image by optimisation.

    Optimises `y = (t_x, t_y, log s, θ, z = b/σ_b)`, the instance being
    $\mathbf{X}(y) = s R(θ)\,\mathbf{x}(b) + t$ (Heap 1998, eq. 2.3), in `n_outer` rounds,
    each solve in pixel-scaled coordinates and followed by `b ← model.constrain(b)` (module
    docstring). With `N` landmarks, `σ` = `sigma`, `S` = `edges`:

    - `energy="fitness"` (solver `"bfgs"`, default, or `"nonlinear_cg"`) minimises
      $E(y) = -F_\tau(\mathbf{X}(y)) + \frac{\text{prior}}{2N\sigma^2}|z|^2$, $F_\tau$ the
      smooth fitness (`image.smooth_fitness`) of the edge image, which round `r < n_outer - 1`
      blurs by a Gaussian of s.d. $\beta_r = (L/4)\,2^{-r}$ px (continuation; the last
      round uses `S` itself).
    - `energy="least_squares"` (`"levenberg_marquardt"`, default, or `"gauss_newton"`): each
      round takes the strongest edge along every normal $n_i$ of the current instance
      (`image.strongest_edges` on `image`: targets $T_i = X_i + dX_i$, strengths $W_i$),
      weights $w_i = \min(W_i / (f_s\,\Delta), 1)$ (the edge's slope against the
      full-strength slope $f_s$ = `measure.full_strength`; Δ = `measure.spacing`), and, with
      $n_i$, $T_i$, $w_i$
      fixed, minimises
      $\frac12\sum_i w_i\,\rho(r_i) + \frac{\text{prior}}{2}|z|^2$,
      $r_i = n_i \cdot (X_i(y) - T_i)$ px: point-to-line distances, so landmarks may slide
      along their edge (the aperture problem), under the Cauchy loss
      $\rho(r) = \sigma^2 \log(1 + r^2/\sigma^2)$, which down-weights edges found more than
      about σ from where the shape puts them. It enters the solver as the residuals
      $\sqrt{w_i}\,r_i\sqrt{\rho(r_i)}/|r_i|$ and $\sqrt{\text{prior}}\,z$. The weight
      multiplies the loss rather than scaling `r` inside it, so the outlier scale is a
      distance whatever the contrast.

    Finally the hard fitness of the result is reported. A solve that meets no tolerance
    within `n_steps` returns its last iterate (`throw=False`; `converged=False`); on a blank
    image only the prior acts. Compiled once per model structure, image size, measure and
    set of static options (`energy`, `solver`, `n_steps`, `n_outer`, `rtol`, `atol`);
    `temperature` and `prior` are traced.

    **Arguments:**
    - `model`: any 2D shape model (the protocol of `models.AbstractShapeModel`).
    - `image`: `(H, W)` grey image, intensities in `[0, 1]`.
    - `pose`: the starting `Similarity2D`; `b`: starting parameters `(t,)` (default 0).
    - `energy`, `solver`: as above. `n_steps`: the most solver steps per round.
    - `measure`: the `jaxshape.image.ContourMeasure`: the normals' sampling and the
      contour's structure (`n_samples`, `spacing`, `closed`, `parts`), the fitness's
      proximity s.d. `sigma` (also the Cauchy scale), the edge image's smoothing and full
      strength, and the edge search's `polarity` and `min_strength`.
    - `temperature`: the soft-max temperature τ of `smooth_fitness`.
    - `prior`: the strength of the Gaussian shape prior (0: none).
    - `rtol`, `atol`: the solvers' Cauchy tolerances on the pixel-scaled step and the energy.
    - `n_outer`: the number of rounds.
    - `edges`: the `(H, W)` edge image `S` (default `image.edge_image(image)` with the
      measure's `smooth` and `full_strength`).

    **Returns:** a `RefineResult`.
    """
    return _prepare(model, image, pose, b, measure, energy, solver, n_steps, temperature, prior,
                    rtol, atol, n_outer, edges, False)


def refine_many(model, image, poses, bs=None, **options) -> RefineResult:
    """`refine` from many starting points at once, in one compiled call (`jax.vmap`).

    **Arguments:**
    - `poses`: a `Similarity2D` whose leaves have a leading axis `P`.
    - `bs`: `(P, t)` starting parameters (default 0).
    - `model`, `image` and keyword `options`: as `refine`, shared by every start.

    **Returns:** a `RefineResult` whose every leaf has a leading axis `P`; start `p` gives
    what `refine` would (to float32 rounding).
    """
    unknown = set(options) - set(_OPTION_NAMES)
    if unknown:
        raise ValueError(f"options: unknown keyword(s) {sorted(unknown)}; expected some of "
                         f"{_OPTION_NAMES}")
    values = {**_DEFAULTS, **options}
    return _prepare(model, image, poses, bs, *(values[k] for k in _OPTION_NAMES), True)


_OPTION_NAMES = ("measure", "energy", "solver", "n_steps", "temperature", "prior", "rtol", "atol",
                 "n_outer", "edges")
_DEFAULTS = {k: inspect.signature(refine).parameters[k].default for k in _OPTION_NAMES}
