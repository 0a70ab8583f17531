"""The hybrid stochastic + ASM tracker (§5.5): the fitness-proportional allocation of a fixed
ASM budget against a NumPy largest-remainder reference, the refiner's schedule (every
particle served exactly its share, in at most `max_per_particle` rounds of
`⌈budget / max_per_particle⌉` lanes whatever the shares), the refinement itself (a particle
given no iterations is left exactly as it was; refined particles gain fitness and equal that
many plain ASM iterations), and the hybrid tracker following a rendered moving shape."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxshape import eval, fit, image, models, track
from jaxshape.geometry import Similarity2D
from jaxshape.track._hybrid import allocate, serve

TH = jnp.linspace(0, 2 * jnp.pi, 40, endpoint=False)
SIZE = (120, 160)


def _blob(p):
    r = 1 + p[0] * jnp.cos(2 * TH) + p[1] * jnp.sin(3 * TH)
    return jnp.stack([r * jnp.cos(TH), -r * jnp.sin(TH)], -1) * 30


@pytest.fixture(scope="module")
def pdm():
    params = jax.random.uniform(jax.random.key(0), (60, 2), minval=-0.25, maxval=0.25)
    return models.PDM.fit(jax.vmap(_blob)(params), variance=0.99)


def _largest_remainder(f, budget, cap):
    f = np.maximum(np.asarray(f, np.float64), 0)
    q = budget * (f / f.sum() if f.sum() > 0 else np.full(len(f), 1 / len(f)))
    n = np.floor(q).astype(int)
    left = budget - n.sum()
    order = np.argsort(-(q - n), kind="stable")
    n[order[:left]] += 1
    return np.minimum(n, cap)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_allocation_is_the_largest_remainder_share_of_the_budget(seed):
    f = np.random.default_rng(seed).uniform(0.2, 0.9, 50).astype(np.float32)
    got = np.asarray(allocate(jnp.asarray(f), 50, 8))
    np.testing.assert_array_equal(got, _largest_remainder(f, 50, 8))
    assert got.sum() == 50  # no cap binds here: the whole budget is given out
    # proportional: a fitter particle never gets fewer iterations
    order = np.argsort(f)
    assert np.all(np.diff(got[order]) >= 0)


def test_allocation_caps_and_degenerate_fitness():
    f = jnp.array([10.0, 0.0, 0.0, 0.0], jnp.float32)
    np.testing.assert_array_equal(np.asarray(allocate(f, 20, 5)), [5, 0, 0, 0])
    np.testing.assert_array_equal(np.asarray(allocate(jnp.zeros(4, jnp.float32), 6, 8)),
                                  [2, 2, 1, 1])
    nan = jnp.array([jnp.nan, 1.0, 1.0], jnp.float32)
    np.testing.assert_array_equal(np.asarray(allocate(nan, 4, 8)), [0, 2, 2])


def _run_schedule(counts, lanes):
    """The refiner's loop with its iteration replaced by a tally: how often each particle is
    served, in how many rounds, using how many lane slots."""
    owed = jnp.asarray(counts, jnp.int32)
    served = np.zeros(len(counts), int)
    rounds = 0
    while bool(jnp.any(owed > 0)):
        index, active = serve(owed, lanes)
        index, active = np.asarray(index), np.asarray(active)
        assert len(set(index.tolist())) == lanes  # distinct: the scatter cannot collide
        served[index[active]] += 1
        owed = owed.at[index].add(-jnp.asarray(active, jnp.int32))
        rounds += 1
    return served, rounds


@pytest.mark.parametrize("shares", ["even", "peaked", "one", "random"])
def test_refiner_schedule_costs_the_budget_not_the_largest_share(shares):
    """Whatever the shares, each particle gets exactly its iterations and the loop runs at
    most `cap` rounds of `⌈B / cap⌉` lanes: `W cap <= B + cap - 1` slots for `B` useful
    iterations. The masked loop it replaces cost `P max_i n_i` (400 for one particle owed 8
    of 50 particles' budget of 50, here at most 56)."""
    budget, cap, n = 50, 8, 50
    f = {"even": np.ones(n), "peaked": np.exp(-np.arange(n) / 2.0),
         "one": np.eye(n)[3], "random": np.random.default_rng(0).uniform(0, 1, n) ** 4}[shares]
    counts = np.asarray(allocate(jnp.asarray(f, jnp.float32), budget, cap))
    lanes = track.ASMRefiner(budget, cap).lanes
    assert lanes == 7
    served, rounds = _run_schedule(counts, lanes)
    np.testing.assert_array_equal(served, counts)
    assert rounds == max(counts.max(), -(-counts.sum() // lanes))  # the optimal makespan
    assert rounds <= cap and lanes * rounds <= budget + cap - 1


@pytest.fixture(scope="module")
def scene(pdm):
    b = 0.8 * pdm.sd
    pose = Similarity2D.create((80.0, 60.0), 1.0, 0.05)
    X = pose.apply(pdm.from_params(b))
    img = image.render_shape(jax.random.key(3), X, SIZE, blur=1.0)
    return img, track.state_vector(pose, b), X


def test_refiner_spends_the_budget_where_the_fitness_is(pdm, scene):
    img, s_true, X = scene
    measure = image.ContourMeasure(n_samples=15)
    prepared = measure.prepare(img)
    offsets = jnp.array([[3.0, -2.0, 0.0, 0.04], [-4.0, 3.0, 0.0, -0.05],
                         [2.0, 2.0, 0.03, 0.0], [25.0, 20.0, 0.0, 0.0]], jnp.float32)
    s = jnp.concatenate([s_true[None, :4] + offsets,
                         jnp.zeros((4, pdm.n_params), jnp.float32)], axis=1)
    pop = track.particles(s)
    opts = fit.ASMOptions()
    refiner = track.ASMRefiner(budget=6, max_per_particle=3, options=opts)
    shapes = track.shapes_of(pdm, s)
    f0 = image.fitness(prepared.edges[0], shapes, n_samples=15)
    # the far particle scores least and is given no iteration
    counts = np.asarray(allocate(f0, 6, 3))
    assert counts[3] == 0 and counts.sum() == 6
    out = refiner(jax.random.key(0), pdm, measure, pop, f0, prepared)
    np.testing.assert_array_equal(np.asarray(out.s[3]), np.asarray(s[3]))
    np.testing.assert_array_equal(np.asarray(out.s_prev), np.asarray(pop.s_prev))
    f1 = image.fitness(prepared.edges[0], track.shapes_of(pdm, out.s), n_samples=15)
    refined = counts > 0
    assert np.all(np.asarray(f1)[refined] > np.asarray(f0)[refined])
    # each refined particle equals that many plain ASM iterations from its start
    i = int(np.argmax(counts))
    pose, b = track.pose_of(s[i]), s[i, 4:]
    for _ in range(int(counts[i])):
        pose, b, _, _ = fit.asm_iteration(pdm, measure, prepared.grey[0], pose, b, opts)
    np.testing.assert_allclose(np.asarray(out.s[i]), np.asarray(track.state_vector(pose, b)),
                               atol=1e-3)


def test_hybrid_tracker_follows_a_moving_shape(pdm):
    b = 0.8 * pdm.sd
    T = 8
    poses = [Similarity2D.create((60.0 + 4 * t, 60.0 - 1.5 * t), 1.0, 0.02 * t) for t in range(T)]
    keys = jax.random.split(jax.random.key(5), T)
    frames = jnp.stack([image.render_shape(k, p.apply(pdm.from_params(b)), SIZE, blur=1.0)
                        for k, p in zip(keys, poses)])
    dyn = track.FokkerPlanck.untrained(pdm, pose_sd=(2.0, 2.0, 0.01, 0.02), shape_sd=0.1)
    s0 = track.state_vector(poses[0], jnp.zeros(pdm.n_params, jnp.float32))
    options = track.CondensationOptions(likelihood="exponential", temperature=0.05)
    trk = track.hybrid_tracker(pdm, dyn, 16, budget=16, max_per_particle=4, options=options)
    init = track.particles(jnp.broadcast_to(s0, (16, s0.shape[0])))
    res = trk.run(jax.random.key(7), frames, init)
    # contour distance: the blob is nearly round, so landmarks may slide along it
    errs = [eval.contour_distance(res.modal_shape[t], p.apply(pdm.from_params(b)), closed=True)
            for t, p in enumerate(poses)]
    assert max(errs) < 2.0, errs
    # the same population without the ASM refinement loses the shape (the point of §5.5)
    plain = track.Condensation(pdm, dyn, 16, options=options)
    lost = plain.run(jax.random.key(7), frames, init)
    last = eval.contour_distance(lost.modal_shape[-1], poses[-1].apply(pdm.from_params(b)),
                                 closed=True)
    assert last > 2 * errs[-1], (last, errs[-1])
    again = trk.run(jax.random.key(7), frames, init)
    np.testing.assert_array_equal(np.asarray(res.modal_state), np.asarray(again.modal_state))


def test_refiner_rejects_bad_settings():
    with pytest.raises(ValueError, match="budget"):
        track.ASMRefiner(budget=0)
    with pytest.raises(ValueError, match="max_per_particle"):
        track.ASMRefiner(max_per_particle=-1)
    with pytest.raises(ValueError, match="options"):
        track.ASMRefiner(options={"n_iter": 3})


def test_the_refiner_and_markov_dynamics_work_with_a_constraint_surface(pdm):
    """Any model with patches (`models.AbstractPatchModel`) carries its particles' patches
    through the refiner: with a constraint surface every refined particle's patch is the
    surface's nearest patch of its refined shape (the protocol's `membership`), and a model
    without patches gives -1."""
    params = jax.random.uniform(jax.random.key(0), (60, 2), minval=-0.25, maxval=0.25)
    cs = models.ConstraintSurface.fit(jax.random.key(1), jax.vmap(_blob)(params), k=4,
                                      space="pca", variance=0.99)
    assert isinstance(cs, models.AbstractPatchModel)
    dyn = track.MarkovDynamics.fit(cs, [np.asarray(jax.vmap(cs.to_params)(
        jax.vmap(_blob)(params)))], pose_sd=(1.0, 1.0, 0.01, 0.01))
    pose = Similarity2D.create((80.0, 60.0), 1.0, 0.0)
    frame = image.render_shape(jax.random.key(3), pose.apply(cs.from_params(
        jnp.zeros(cs.n_params))), SIZE, blur=1.0)
    s = jnp.broadcast_to(track.state_vector(pose, 0.5 * cs.param_sd), (6, 4 + cs.n_params))
    parts = track.particles(s, jnp.zeros(6, jnp.int32))
    measure = image.ContourMeasure(closed=True)
    out = track.ASMRefiner(6, 2)(None, cs, measure, parts, jnp.ones(6), measure.prepare(frame))
    expect = np.asarray(jax.vmap(cs.patches.nearest)(out.s[:, 4:]))
    np.testing.assert_array_equal(np.asarray(out.patch), expect)
    assert dyn.transition.shape == (cs.k, cs.k)  # its patches are the surface's
    assert int(pdm.membership(jnp.zeros(pdm.n_params))) == -1
