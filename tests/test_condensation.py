"""CONDENSATION: the resamplers (statistics, float64 and filterpy references, -inf weights, ESS),
the tracker on a rendered moving ellipse (accuracy, eq 2.14, determinism, flat memory, one
compilation, blank frames, the refiner hook), bad input, and the benchmark's quick run."""

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _helpers import run_quick
from jaxtyping import Array, Float

from jaxshape import image, models, track
from jaxshape.geometry import Similarity2D
from jaxshape.image import ContourMeasure
from jaxshape.track import _condensation, _resample

RESAMPLERS = ("multinomial", "systematic", "stratified")


def _uniforms(name, key, n):
    """The uniforms each resampler documents drawing."""
    shape = () if name == "systematic" else (n,)
    return np.asarray(jax.random.uniform(key, shape, jnp.float32), np.float64)


def _cumulative_and_pointers(name, key, log_weights, n):
    """float64 NumPy: the normalised cumulative weights and the resampler's pointers, from its
    own uniforms."""
    lw = np.asarray(log_weights, np.float64)
    c = np.cumsum(np.exp(lw - lw.max()))
    c /= c[-1]
    u = _uniforms(name, key, n)
    return c, (u if name == "multinomial" else (np.arange(n) + u) / n)


def _reference(name, key, log_weights, n):
    """float64 NumPy: cumsum + searchsorted with the resampler's own uniforms."""
    c, pointers = _cumulative_and_pointers(name, key, log_weights, n)
    return np.minimum(np.searchsorted(c, pointers, side="right"), len(c) - 1)


def _pointer_margin(name, key, log_weights, n):
    """float64: the smallest distance of the resampler's pointers to a boundary of the
    normalised cumulative weights (fractions of the total)."""
    c, pointers = _cumulative_and_pointers(name, key, log_weights, n)
    return float(np.min(np.abs(pointers[:, None] - c[None, :-1])))


# ---- resampling ---------------------------------------------------------------------------


def test_resampled_frequencies_match_the_weights():
    """Over 40 keys (P = n = 1000): systematic chooses each particle ⌊n w⌋ or ⌈n w⌉ times (an
    exact property), stratified within 2 of n w; multinomial's pooled counts pass a chi-square
    test; every resampler's mean count is n w (unbiased); multinomial's and stratified's draws
    are exactly the float64 reference's for their documented uniforms; multinomial's come out
    unsorted, the others' sorted."""
    rng = np.random.default_rng(0)
    p = n = 1000
    reps = 40
    lw = (1.5 * rng.normal(size=p)).astype(np.float32)
    w = np.exp(lw.astype(np.float64) - lw.max())
    w /= w.sum()
    keys = jax.random.split(jax.random.key(0), reps)
    for name in RESAMPLERS:
        fn = track.RESAMPLERS[name]
        draws = [np.asarray(fn(k, lw, n)) for k in keys]
        counts = np.stack([np.bincount(d, minlength=p) for d in draws])
        assert counts.sum(axis=1).tolist() == [n] * reps
        if name == "systematic":
            assert np.all(counts >= np.floor(n * w) - 1e-9)
            assert np.all(counts <= np.ceil(n * w) + 1e-9)
        if name == "stratified":
            assert np.all(np.abs(counts - n * w) < 2)
        if name != "systematic":
            # a pointer decides by comparison with float32 cumulative weights: exact equality
            # with the float64 reference needs every pointer clear of every boundary by more
            # than their rounding (~1e-7 of the total at P = 1000)
            assert _pointer_margin(name, keys[0], lw, n) > 1e-7
            assert np.array_equal(draws[0], _reference(name, keys[0], lw, n))
        if name == "multinomial":
            pooled = counts.sum(0)
            expect = reps * n * w
            chi2 = np.sum((pooled - expect) ** 2 / expect)  # 999 dof: mean 999, sd 45
            assert chi2 < 999 + 5 * 45
            assert np.any(np.diff(draws[0]) < 0)
        else:
            assert all(np.all(np.diff(d) >= 0) for d in draws)
        # unbiased: mean count over keys vs n w, within 5 standard errors of a multinomial
        se = np.sqrt(n * w * (1 - w) / reps)
        assert np.all(np.abs(counts.mean(0) - n * w) < 5 * se + 0.05), name


def test_resamplers_agree_with_float64_numpy_and_filterpy_at_a_million(monkeypatch):
    """10^6 log-normal weights: >= 99.9% of indices equal a float64 cumsum + searchsorted with the
    same uniforms (the rest off by one), and filterpy's systematic_resample given the same
    offset; a float32 NumPy cumsum gets most of them wrong (its resolution near 1 is coarser
    than the boundaries' spacing). Stratified
    shares systematic's counting (only its offsets differ), so the two searches are checked."""
    n = 1_000_000
    lw = (2.0 * np.random.default_rng(3).normal(size=n)).astype(np.float32)
    key = jax.random.key(4)
    ours = {}
    for name in ("multinomial", "systematic"):
        idx = ours[name] = np.asarray(track.RESAMPLERS[name](key, lw, n))
        ref = _reference(name, key, lw, n)
        assert idx.dtype == np.int32 and idx.shape == (n,)
        assert np.mean(idx == ref) > 0.999, name
        assert np.max(np.abs(idx.astype(np.int64) - ref)) <= 1
    c32 = np.cumsum(np.exp(lw - lw.max()))
    c32 /= c32[-1]
    u = (np.arange(n) + _uniforms("systematic", key, n)) / n
    ref = _reference("systematic", key, lw, n)
    assert np.mean(np.searchsorted(c32, u.astype(np.float32), side="right") == ref) < 0.5
    resampling = pytest.importorskip("filterpy.monte_carlo.resampling")
    w = np.exp(lw.astype(np.float64) - lw.max())
    offset = _uniforms("systematic", key, n)
    monkeypatch.setattr(resampling, "random", lambda: offset)
    assert np.mean(ours["systematic"] == resampling.systematic_resample(w / w.sum())) > 0.999


def test_minus_infinity_never_chosen_and_all_minus_infinity_is_uniform():
    rng = np.random.default_rng(7)
    p = 1000
    lw = rng.normal(size=p).astype(np.float32)
    lw[rng.random(p) < 0.9] = -np.inf
    lw[:5] = -np.inf  # leading zeros, for a pointer at 0
    lw[-5:] = -np.inf  # trailing zeros, for the pointer nearest 1
    lw[17] = np.nan  # NaN counts as -inf
    bad = ~np.isfinite(lw)
    for k in jax.random.split(jax.random.key(8), 20):
        for name in RESAMPLERS:
            idx = np.asarray(track.RESAMPLERS[name](k, lw, p))
            assert not np.any(bad[idx]), name
    # pointers at exactly 0 and just below 1 (the uniform draw's extremes)
    for offset in (0.0, 1.0 - 2.0**-24):
        idx = np.asarray(jax.jit(_resample._sorted_pointers, static_argnums=2)(
            jnp.asarray(lw), jnp.float32(offset), p))
        assert not np.any(bad[idx])
        assert np.all(np.diff(idx) >= 0)
    # a single finite weight takes every draw; all -inf: uniform (systematic: each once)
    one = np.full(p, -np.inf, np.float32)
    one[123] = 0.0
    for name in RESAMPLERS:
        assert np.all(np.asarray(track.RESAMPLERS[name](jax.random.key(9), one, p)) == 123)
    none = np.full(p, -np.inf, np.float32)
    assert np.array_equal(np.asarray(track.systematic(jax.random.key(9), none, p)),
                          np.arange(p))
    counts = np.bincount(np.asarray(track.multinomial(jax.random.key(9), none, p)), minlength=p)
    assert counts.max() < 10  # uniform: one in p each, not one particle taking them all


def test_normalise_and_effective_sample_size():
    p = 1000
    np.testing.assert_allclose(track.effective_sample_size(np.zeros(p, np.float32)), p,
                               rtol=1e-5)
    one = np.full(p, -np.inf, np.float32)
    one[3] = 5.0
    np.testing.assert_allclose(track.effective_sample_size(one), 1.0, rtol=1e-6)
    np.testing.assert_allclose(track.effective_sample_size(np.log([1.0, 1.0, 2.0])),
                               1 / (0.25**2 * 2 + 0.5**2), rtol=1e-5)
    lw = np.array([300.0, 299.0, -np.inf, 0.0], np.float32)  # exp would overflow
    out = np.asarray(track.normalise(lw))
    ref = lw.astype(np.float64) - np.log(np.sum(np.exp(lw.astype(np.float64) - 300))) - 300
    np.testing.assert_allclose(out[np.isfinite(ref)], ref[np.isfinite(ref)], atol=1e-5)
    assert out[2] == -np.inf
    np.testing.assert_allclose(track.normalise(np.full(4, -np.inf, np.float32)), -np.log(4.0),
                               rtol=1e-6)
    # jit-able, n static
    f = jax.jit(track.systematic, static_argnums=2)
    k = jax.random.key(0)
    assert np.array_equal(np.asarray(f(k, one, 7)), np.full(7, 3))
    assert float(jax.jit(track.effective_sample_size)(jnp.zeros(8))) == pytest.approx(8.0)


def test_resampler_bad_input():
    k = jax.random.key(0)
    with pytest.raises(ValueError, match="n:"):
        track.systematic(k, np.zeros(4), 0)
    with pytest.raises(ValueError, match="n:"):
        track.multinomial(k, np.zeros(4), 2.5)
    with pytest.raises(ValueError, match="log_weights:"):
        track.stratified(k, np.zeros((2, 2)), 4)
    with pytest.raises(ValueError, match="log_weights:"):
        track.systematic(k, np.zeros(0), 4)
    with pytest.raises(ValueError, match="key:"):
        track.systematic(np.zeros(3), np.zeros(4), 4)
    with pytest.raises(ValueError, match="log_weights:"):
        track.effective_sample_size("abc")


# ---- the tracker ----------------------------------------------------------------------------

TRACES = {"propagate": 0}


class RandomWalk(track.AbstractDynamics):
    """A Gaussian random walk, `s' = s + sd ω`; counts its traces (one per compilation). The
    population is drawn with one key, not one per particle: the same distribution, and
    seconds less to compile for every tracker configuration the tests build."""

    sd: Float[Array, " d"]

    @property
    def dim(self):
        return self.sd.shape[0]

    def propagate(self, key, particle):
        s = particle.s + self.sd * jax.random.normal(key, particle.s.shape, particle.s.dtype)
        return track.Particles(s, particle.s, particle.patch)

    def propagate_many(self, key, population):
        TRACES["propagate"] += 1
        return self.propagate(key, population)


class Toward(eqx.Module):
    """A refiner moving every particle a fraction `alpha` of the way to `target` (alpha 0: the
    identity; 1: onto the target)."""

    target: Float[Array, " d"]
    alpha: Float[Array, ""]

    def __call__(self, key, model, measure, particles, fitness, image):
        assert fitness.shape == particles.s.shape[:1] and isinstance(image.grey, tuple)
        assert measure == MEASURE  # the tracker's own measurement, passed to its refiner
        s = particles.s + self.alpha * (self.target - particles.s)
        return track.Particles(s, particles.s_prev, particles.patch)


TH = jnp.linspace(0, 2 * jnp.pi, 32, endpoint=False)
T, SIZE, P = 8, (120, 160), 300
# smooth=0: the frames are rendered blurred already (and it compiles faster)
MEASURE = ContourMeasure(smooth=0.0)
EXPONENTIAL = track.CondensationOptions(likelihood="exponential")


def _ellipse(a, b):
    return jnp.stack([a * jnp.cos(TH), -b * jnp.sin(TH)], -1)


@functools.cache
def _ellipse_pdm(cls=models.PDM):
    """A 2-mode PDM of 40 centred, upright ellipses with semi-axes in [18, 30] px: their PCA
    taken directly in NumPy (they need no alignment), which spares the tests compiling
    Procrustes."""
    ab = np.random.default_rng(0).uniform(18, 30, (40, 2))
    x = np.stack([np.asarray(_ellipse(a, b)).reshape(-1) for a, b in ab])
    mean = x.mean(0)
    _, sv, vt = np.linalg.svd(x - mean, full_matrices=False)
    var = sv**2 / (len(x) - 1)
    f32 = functools.partial(jnp.asarray, dtype=jnp.float32)
    return cls(mean=f32(mean.reshape(-1, 2)), modes=f32(vt[:2].T), variances=f32(var[:2]),
               eigenvalues=f32(var))


@pytest.fixture(scope="module")
def scene():
    """An ellipse PDM; a 32-landmark ellipse moving (3, 1.5) px per frame over 8 rendered
    120x160 frames, and a still one; their true states."""
    pdm = _ellipse_pdm()
    b = pdm.to_params(_ellipse(27.0, 20.0))
    states, moving, still = [], [], []
    for t in range(T):
        pose = Similarity2D.create((60.0 + 3 * t, 60.0 + 1.5 * t), 1.0, 0.1)
        states.append(np.asarray(track.state_vector(pose, b)))
        k = jax.random.key(10 + t)
        moving.append(image.render_shape(k, pose.apply(pdm.from_params(b)), SIZE, noise=0.02))
        x = Similarity2D.create((80.0, 60.0), 1.0, 0.1).apply(pdm.from_params(b))
        still.append(image.render_shape(k, x, SIZE, noise=0.02))
    truth = np.stack([np.asarray(track.shapes_of(pdm, jnp.asarray(s))) for s in states])
    still_state = np.asarray(track.state_vector(Similarity2D.create((80.0, 60.0), 1.0, 0.1), b))
    return {"pdm": pdm, "moving": np.stack(moving), "still": np.stack(still), "truth": truth,
            "still_state": still_state}


def _tracker(pdm, refiner=None):
    sd = jnp.concatenate([jnp.array([3.0, 3.0, 0.03, 0.045]), 0.15 * pdm.sd])
    return track.Condensation(pdm, RandomWalk(sd), P, measure=MEASURE, options=EXPONENTIAL,
                              refiner=refiner)


def _init(tracker, key, centre=(60.0, 60.0)):
    return tracker.init(key, centre, 8.0, scale=(0.9, 1.1), angle=(-0.1, 0.3))


def _err(a, b):
    return float(np.mean(np.linalg.norm(np.asarray(a) - np.asarray(b), axis=-1)))


@pytest.fixture(scope="module")
def runs(scene):
    """The runs several tests share (two compilations: keep_populations off and on)."""
    tracker = _tracker(scene["pdm"])
    key = jax.random.key(5)
    init = _init(tracker, key)
    before = TRACES["propagate"]
    plain = tracker.run(key, scene["moving"], init)
    traces = TRACES["propagate"] - before
    again = tracker.run(key, scene["moving"], init)
    other = tracker.run(jax.random.key(6), scene["moving"] * 0.9 + 0.05, init)
    after = TRACES["propagate"] - before
    kept = tracker.run(key, scene["moving"], init, keep_populations=True)
    return {"tracker": tracker, "init": init, "plain": plain, "again": again, "other": other,
            "kept": kept, "traces": (traces, after)}


def test_condensation_tracks_a_moving_ellipse(scene, runs):
    """The mean shape (eq 2.14) stays within 2.5 px of the truth on every frame while it moves
    23 px, and the (noisier) modal shape ends within 4 px."""
    plain, truth = runs["plain"], scene["truth"]
    assert _err(truth[-1], truth[0]) > 20
    assert max(_err(plain.mean_shape[t], truth[t]) for t in range(T)) < 2.5
    assert _err(plain.modal_shape[-1], truth[-1]) < 4.0
    assert np.all(np.asarray(plain.modal_fitness) > 0.5)
    assert plain.modal_state.shape == (T, 6) and plain.modal_shape.shape == (T, 32, 2)
    assert plain.modal_patch.tolist() == [-1] * T
    assert np.all((np.asarray(plain.ess) >= 1) & (np.asarray(plain.ess) <= P))
    assert plain.states is None and plain.log_weights is None and plain.patches is None
    assert plain.particles.s.shape == (P, 6) and plain.final_log_weights.shape == (P,)


def test_mean_is_eq_2_14_of_the_kept_population(scene, runs):
    """mean_state = Σ w s / Σ w over the kept population (NumPy, float64), its shape and the
    fitness estimates agree with the kept arrays, and log w = f / temperature."""
    kept, tracker = runs["kept"], runs["tracker"]
    s = np.asarray(kept.states, np.float64)
    lw = np.asarray(kept.log_weights, np.float64)
    w = np.exp(lw - lw.max(axis=1, keepdims=True))
    mean = np.einsum("tp,tpd->td", w, s) / w.sum(axis=1, keepdims=True)
    np.testing.assert_allclose(kept.mean_state, mean, rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(kept.mean_shape, track.shapes_of(scene["pdm"], kept.mean_state),
                               atol=1e-3)
    best = lw.argmax(axis=1)
    np.testing.assert_array_equal(kept.modal_state, s[np.arange(T), best].astype(np.float32))
    np.testing.assert_allclose(kept.modal_fitness, np.asarray(kept.fitness)[np.arange(T), best])
    temperature = tracker.options.temperature
    np.testing.assert_allclose(kept.log_weights, np.asarray(kept.fitness) / temperature,
                               rtol=1e-6)
    ess = 1 / np.sum((w / w.sum(axis=1, keepdims=True)) ** 2, axis=1)
    np.testing.assert_allclose(kept.ess, ess, rtol=1e-4)
    mean_fit = image.fitness(image.edge_image(scene["moving"][-1], sigma=tracker.measure.smooth),
                             kept.mean_shape[-1])
    np.testing.assert_allclose(kept.mean_fitness[-1], mean_fit, atol=1e-5)
    np.testing.assert_array_equal(kept.patches, -1)
    assert kept.states.shape == (T, P, 6) and kept.log_weights.shape == (T, P)


def _resampling_margin(key, log_weights, n):
    """Over the frames of a run with key `key`, how close the systematic resampler's pointers
    come to a boundary of the cumulative weights, in pointer units (`1/n` apart): how much
    rounding of the log weights the run can take before it draws other particles.
    `log_weights` `(T, P)` are the weights each frame is resampled from."""
    _, k_frames = jax.random.split(key)
    return n * min(_pointer_margin("systematic", jax.random.split(k, 3)[0], lw, n)
                   for k, lw in zip(jax.random.split(k_frames, len(log_weights)), log_weights))


def test_determinism_keep_populations_and_one_compilation(runs):
    """Same key, same result; another key (and frames) differs; keep_populations changes no
    estimate; a second run of the same shapes does not compile again."""
    plain, again, other, kept = runs["plain"], runs["again"], runs["other"], runs["kept"]
    fields = ("modal_state", "mean_state", "modal_fitness", "mean_fitness", "ess",
              "modal_shape", "mean_shape", "modal_patch", "final_log_weights")
    for name in fields:  # the same compiled program twice: bit for bit
        np.testing.assert_array_equal(getattr(plain, name), getattr(again, name))
    # keep_populations adds outputs to the scan, so it is another compiled program, which XLA
    # may fuse and so round differently. Its particles are the same only while no resampling
    # pointer lies within that rounding of a boundary of the cumulative weights: check that
    # first (each frame's weights come from the previous frame; frame 0's are uniform).
    resampled_from = np.concatenate([np.zeros((1, P)), np.asarray(kept.log_weights)[:-1]])
    assert _resampling_margin(jax.random.key(5), resampled_from, P) > 1e-4
    # the estimates then agree to float32 rounding: the fitness sums ~700 samples of values
    # <= 1 (~2e-6), log w = f / 0.05, states are ~100 px
    for name in fields:
        np.testing.assert_allclose(getattr(plain, name), getattr(kept, name), rtol=1e-5,
                                   atol=1e-4, err_msg=name)
    np.testing.assert_allclose(plain.particles.s, kept.particles.s, rtol=1e-6, atol=1e-4)
    np.testing.assert_array_equal(kept.states[-1], kept.particles.s)
    assert not np.array_equal(np.asarray(plain.mean_state), np.asarray(other.mean_state))
    traces, after = runs["traces"]
    assert traces == 1 and after == traces  # compiled once, reused for new keys and frames


def test_fitness_is_finite_on_blank_frames_and_run_continues(scene, runs):
    """Blank frames: every fitness is 0, the weights stay uniform (ESS = P), nothing is NaN;
    uint8 frames are read as /255; a run continues from a previous one's final population."""
    tracker, plain = runs["tracker"], runs["plain"]
    blank = tracker.run(jax.random.key(1), np.zeros((T,) + SIZE, np.uint8), runs["init"])
    assert np.all(np.isfinite(np.asarray(blank.modal_state)))
    np.testing.assert_array_equal(blank.modal_fitness, 0.0)
    np.testing.assert_array_equal(blank.mean_fitness, 0.0)
    np.testing.assert_allclose(blank.ess, P, rtol=1e-4)
    frames8 = np.round(scene["moving"] * 255).astype(np.uint8)
    as8 = tracker.run(jax.random.key(5), frames8, runs["init"])
    assert _err(as8.mean_shape[-1], plain.mean_shape[-1]) < 1.0
    more = tracker.run(jax.random.key(7), scene["moving"][::-1], plain.particles,
                       log_weights=plain.final_log_weights)
    assert _err(more.mean_shape[0], scene["truth"][-1]) < 4.0  # picks up where it ended


def test_step_is_one_frame_of_run(scene, runs):
    """`step` (pure, jit-able) on the first frame gives run's first estimate, given the key run
    uses for that frame."""
    tracker, init, kept = runs["tracker"], runs["init"], runs["kept"]
    _, k_frames = jax.random.split(jax.random.key(5))
    k0 = jax.random.split(k_frames, T)[0]
    moved, lw, est = tracker.step(k0, init, jnp.zeros(P), scene["moving"][0])
    np.testing.assert_allclose(moved.s, kept.states[0], rtol=1e-6, atol=1e-5)
    np.testing.assert_allclose(lw, kept.log_weights[0], rtol=1e-6, atol=1e-5)
    np.testing.assert_allclose(est.mean_state, kept.mean_state[0], rtol=1e-6, atol=1e-5)
    assert isinstance(est, track.FrameEstimate) and est.modal_shape.shape == (32, 2)


def test_refiner_hook(scene):
    """A refiner that is the identity changes no particle (the scores only by rounding); one
    that moves every particle onto the true state raises the fitness to the truth's, so its
    output is what gets measured."""
    pdm, frames, target = scene["pdm"], scene["still"], jnp.asarray(scene["still_state"])
    key = jax.random.key(11)
    base = _tracker(pdm)
    init = _init(base, key, centre=(80.0, 60.0))
    ref = base.run(key, frames, init, keep_populations=True)
    identity = _tracker(pdm, refiner=Toward(target, jnp.float32(0.0)))
    # Each frame stepped by both trackers from the same population with uniform weights: the
    # resampling's cumulative sums are then exact integers, so both draw the same particles
    # whatever the rounding, and `s + 0 (target - s)` is `s` exactly. With a refiner the step
    # is another compiled program, whose float reductions XLA may order differently (the
    # log weights differ by up to 1e-5 with FMA at the suite's settings); two whole runs
    # would compare resampling decisions taken on those differently rounded weights.
    _, k_frames = jax.random.split(key)
    uniform = jnp.zeros(P, jnp.float32)
    for t, k in enumerate(jax.random.split(k_frames, T)):
        s = init.s if t == 0 else jnp.asarray(ref.states[t - 1])
        pop = track.Particles(s, s, jnp.full(P, -1, jnp.int32))
        plain_pop, plain_lw, _ = base.step(k, pop, uniform, frames[t])
        same_pop, same_lw, _ = identity.step(k, pop, uniform, frames[t])
        np.testing.assert_array_equal(same_pop.s, plain_pop.s)
        # log w = f / 0.05: a reordered float32 sum of ~700 samples of f <= 1 errs by ~2e-6
        # in f, ~3e-5 in log w
        np.testing.assert_allclose(same_lw, plain_lw, rtol=1e-6, atol=1e-4)
    onto = eqx.tree_at(lambda t: t.refiner.alpha, identity, jnp.float32(1.0))
    moved = onto.run(key, frames, init, keep_populations=True)
    np.testing.assert_allclose(moved.states, np.broadcast_to(target, moved.states.shape),
                               atol=1e-4)
    truth_fit = image.fitness(image.edge_image(frames[0], sigma=base.measure.smooth),
                              track.shapes_of(pdm, target))
    np.testing.assert_allclose(moved.fitness[0], truth_fit, atol=1e-5)
    assert np.all(np.asarray(moved.modal_fitness) > np.asarray(ref.modal_fitness))
    assert np.all(np.asarray(moved.mean_fitness) > np.asarray(ref.mean_fitness))


def test_init_samples_the_prior(scene, runs):
    pdm, tracker = scene["pdm"], runs["tracker"]
    pop = tracker.init(jax.random.key(0), (50.0, 40.0), (10.0, 5.0), scale=(0.5, 2.0),
                       angle=(-0.2, 0.4))
    s = np.asarray(pop.s)
    assert np.array_equal(s, np.asarray(pop.s_prev)) and np.all(np.asarray(pop.patch) == -1)
    assert np.all(np.abs(s[:, 0] - 50) <= 10) and np.all(np.abs(s[:, 1] - 40) <= 5)
    assert np.all((s[:, 2] >= np.log(0.5) - 1e-6) & (s[:, 2] <= np.log(2.0) + 1e-6))
    assert np.all((s[:, 3] >= -0.2) & (s[:, 3] <= 0.4))
    np.testing.assert_allclose(s[:, 2].mean(), 0.0, atol=0.1)  # log-uniform
    np.testing.assert_allclose(s[:, 0].std(), 20 / np.sqrt(12), rtol=0.12)
    b = s[:, 4:]
    assert np.all(np.abs(b) <= 3 * np.asarray(pdm.sd) + 1e-5)  # constrained (PDM box, ±3 sd)
    np.testing.assert_allclose(b.std(axis=0), np.asarray(pdm.sd), rtol=0.15)
    # run(init=None): over the whole image, default scale and angle ranges
    auto = tracker.run(jax.random.key(3), scene["moving"], keep_populations=True)
    first = np.asarray(auto.states[0])
    assert first[:, 0].min() < 40 and first[:, 0].max() > 120  # spread over the 160 px width


class _Patched(models.PDM):
    """A PDM with a (made-up) patch membership, standing in for an HPDM."""

    def membership(self, b):
        return (b[0] > 0).astype(jnp.int32) + 2 * (b[1] > 0).astype(jnp.int32)


def test_init_patch_from_membership():
    """A model with patches (an HPDM's `membership`) gives each particle its patch."""
    patched = _ellipse_pdm(_Patched)
    tracker = track.Condensation(patched, RandomWalk(jnp.ones(6)), P)
    pop = tracker.init(jax.random.key(1), (50.0, 40.0), 5.0)
    np.testing.assert_array_equal(pop.patch, jax.vmap(patched.membership)(pop.s[:, 4:]))
    assert pop.patch.dtype == jnp.int32 and set(np.asarray(pop.patch).tolist()) == {0, 1, 2, 3}


def test_likelihoods():
    """`fitness`: log w = log f, floored at float32's smallest normal; `exponential`: f / τ."""
    pdm = _ellipse_pdm()
    f = jnp.array([0.0, 0.25, 1.0])
    thesis = track.Condensation(pdm, RandomWalk(jnp.ones(6)), 3)
    np.testing.assert_allclose(thesis._log_weights(f),
                               [np.log(_condensation.FITNESS_FLOOR), np.log(0.25), 0.0])
    expo = track.Condensation(pdm, RandomWalk(jnp.ones(6)), 3, options=track.CondensationOptions(
        likelihood="exponential", temperature=0.1))
    np.testing.assert_allclose(expo._log_weights(f), [0.0, 2.5, 10.0])


def test_tracker_bad_input(scene, runs):
    pdm, tracker = scene["pdm"], runs["tracker"]
    rw = RandomWalk(jnp.ones(6))
    with pytest.raises(ValueError, match="n_particles:"):
        track.Condensation(pdm, rw, 0)
    with pytest.raises(ValueError, match="n_particles:"):
        track.Condensation(pdm, rw, -5)
    with pytest.raises(ValueError, match="resampling:"):
        track.CondensationOptions(resampling="residual")
    with pytest.raises(ValueError, match="likelihood:"):
        track.CondensationOptions(likelihood="gaussian")
    with pytest.raises(ValueError, match="temperature:"):
        track.CondensationOptions(temperature=0.0)
    with pytest.raises(ValueError, match="options:"):
        track.Condensation(pdm, rw, 10, options={"likelihood": "fitness"})
    with pytest.raises(ValueError, match="measure:"):
        track.Condensation(pdm, rw, 10, measure="edges")
    with pytest.raises(TypeError):  # the measurement settings belong to the measure
        track.Condensation(pdm, rw, 10, n_samples=21)
    with pytest.raises(ValueError, match="dynamics:"):
        track.Condensation(pdm, RandomWalk(jnp.ones(5)), 10)
    with pytest.raises(ValueError, match="dynamics:"):
        track.Condensation(pdm, "walk", 10)
    with pytest.raises(ValueError, match="model:"):
        track.Condensation(np.zeros((3, 2)), rw, 10)
    with pytest.raises(ValueError, match="n_samples:"):
        track.Condensation(pdm, rw, 10, measure=ContourMeasure(n_samples=20))
    key = jax.random.key(0)
    frames = scene["moving"]
    with pytest.raises(ValueError, match="frames:"):
        tracker.run(key, frames[0])  # (H, W): wrong rank
    with pytest.raises(ValueError, match="frames:"):
        tracker.run(key, frames[:0])
    nan = frames.copy()
    nan[2, 5, 5] = np.nan
    with pytest.raises(ValueError, match="frames:"):
        tracker.run(key, nan)
    with pytest.raises(ValueError, match="key:"):
        tracker.run(0, frames)
    with pytest.raises(ValueError, match="key:"):
        tracker.init(np.zeros(3), (0, 0), 1)
    with pytest.raises(ValueError, match="init.s:"):
        tracker.run(key, frames, track.particles(jnp.zeros((P + 1, 6))))
    with pytest.raises(ValueError, match="init:"):
        tracker.run(key, frames, jnp.zeros((P, 6)))
    with pytest.raises(ValueError, match="log_weights:"):
        tracker.run(key, frames, runs["init"], log_weights=np.zeros(3))
    with pytest.raises(ValueError, match="scale:"):
        tracker.init(key, (0, 0), 1, scale=(0.0, 1.0))
    with pytest.raises(ValueError, match="angle:"):
        tracker.init(key, (0, 0), 1, angle=(1.0, 0.0))
    with pytest.raises(ValueError, match="centre:"):
        tracker.init(key, (0, 0, 0), 1)
    with pytest.raises(ValueError, match="half_extent:"):
        tracker.init(key, (0, 0), -1.0)
    with pytest.raises(ValueError, match="frame:"):
        tracker.step(key, runs["init"], jnp.zeros(P), frames)


# ---- the benchmark ----------------------------------------------------------------------------


def test_perf_condensation_quick(tmp_path):
    result, _ = run_quick("perf_condensation.py", tmp_path)
    assert result["params"]["sizes"] == [50, 150]
    for r in result["results"]:
        for name in ("jax_median_s", "compile_s", "numpy_median_s", "ratio_numpy_over_jax",
                     "temp_bytes", "population_bytes"):
            assert np.isfinite(r[name]) and r[name] > 0, name
        assert r["fitness_max_abs_diff"] < 1e-3
    # the resamplers' own timing, on 10^4 weights at --quick size
    resampling = result["resampling_1e4"]
    assert set(resampling) == {*RESAMPLERS, "numpy_systematic"}
    assert all(r["median_s"] > 0 for r in resampling.values())
    assert set(result["held"]) == {"jax_faster_than_numpy_at_every_size",
                                   "fitness_agrees_with_numpy"}
