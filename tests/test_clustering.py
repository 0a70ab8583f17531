"""k-means (HPDM patches, §4.3.1) and EM Gaussian mixtures (§4.6) against scikit-learn and
SciPy: objective values, fixed points, determinism, empty / collapsing clusters, errors."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.stats import multivariate_normal
from sklearn.cluster import KMeans
from sklearn.datasets import make_blobs
from sklearn.mixture import GaussianMixture as SkGaussianMixture

from jaxshape.models import _gmm, _kmeans
from jaxshape.models._gmm import GaussianMixture, fit_gmm, select_k_bic
from jaxshape.models._kmeans import _lloyd, assign, kmeans, kmeans_plusplus, soft_assign


def blobs(n=500, d=5, centres=8, seed=0):
    x, _ = make_blobs(n, n_features=d, centers=centres, cluster_std=1.5, random_state=seed)
    return x.astype(np.float32)


def arc(key, n=500):
    """A noisy half-ring: a curved 2D set with no natural clusters (like a curved VSR)."""
    k1, k2 = jax.random.split(key)
    theta = jax.random.uniform(k1, (n,), minval=0.0, maxval=np.pi)
    ring = jnp.stack([jnp.cos(theta), jnp.sin(theta)], axis=1) * 3.0
    return np.asarray(ring + 0.15 * jax.random.normal(k2, (n, 2)))


def inertia_np(x, centres):
    d2 = ((np.asarray(x, np.float64)[:, None] - np.asarray(centres, np.float64)[None]) ** 2)
    return d2.sum(-1).min(1).sum()


# --------------------------------------------------------------------------- k-means


def test_kmeans_inertia_matches_sklearn_on_blobs(getkey):
    x = blobs()
    ours = kmeans(getkey(), x, 8)
    ref = KMeans(8, n_init=10, random_state=0).fit(x)
    assert float(ours.inertia) <= 1.02 * ref.inertia_
    np.testing.assert_allclose(float(ours.inertia), inertia_np(x, ours.centres), rtol=1e-4)


def test_kmeans_inertia_matches_sklearn_on_a_curved_set(getkey):
    x = arc(getkey())
    ours = kmeans(getkey(), x, 10)
    ref = KMeans(10, n_init=10, random_state=0).fit(x)
    assert float(ours.inertia) <= 1.03 * ref.inertia_


def test_kmeans_labels_are_nearest_centres_and_centres_are_means(getkey):
    x = arc(getkey())
    res = kmeans(getkey(), x, 10, tol=0.0, max_iter=300)
    assert res.labels.dtype == jnp.int32 and res.labels.shape == (x.shape[0],)
    assert res.centres.shape == (10, 2) and res.centres.dtype == jnp.float32
    np.testing.assert_array_equal(res.labels, assign(x, res.centres))
    d2 = ((x[:, None].astype(np.float64) - np.asarray(res.centres, np.float64)[None]) ** 2).sum(-1)
    own = d2[np.arange(len(x)), np.asarray(res.labels)]
    assert np.all(own <= d2.min(1) + 1e-4)
    assert int(res.n_iter) < 300  # converged: a Lloyd fixed point
    for i in range(10):
        members = x[np.asarray(res.labels) == i]
        np.testing.assert_allclose(res.centres[i], members.mean(0), atol=1e-4)


def test_kmeans_same_key_same_result_different_keys_differ(getkey):
    x = arc(getkey())
    key = getkey()
    a, b = kmeans(key, x, 10), kmeans(key, x, 10)
    for u, v in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_array_equal(u, v)
    inertias = {float(kmeans(getkey(), x, 10, n_init=1).inertia) for _ in range(6)}
    assert len(inertias) > 1


def test_tolerances_and_iteration_limits_do_not_retrace(getkey):
    x = arc(getkey())
    kmeans(getkey(), x, 10)
    before = _kmeans._kmeans._cache_size()
    kmeans(getkey(), x, 10, max_iter=7, tol=1e-3)
    assert _kmeans._kmeans._cache_size() == before
    y = mixture_data()
    fit_gmm(getkey(), y, 3)
    before = _gmm._fit_gmm._cache_size()
    fit_gmm(getkey(), y, 3, n_iter=5, tol=1e-2, reg_covar=1e-4)
    assert _gmm._fit_gmm._cache_size() == before


def test_kmeans_more_clusters_than_distinct_points_stays_finite(getkey):
    distinct = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 5.0], [3.0, 3.0]], np.float32)
    x = np.repeat(distinct, 125, axis=0)  # the curved set's shape: no new compilation
    res = kmeans(getkey(), x, 10)
    assert np.all(np.isfinite(res.centres)) and np.isfinite(float(res.inertia))
    assert float(res.inertia) == pytest.approx(0.0, abs=1e-6)
    # every centre is one of the points (re-seeded from data, never a 0/0 mean)
    d = np.abs(np.asarray(res.centres)[:, None] - distinct[None]).sum(-1).min(1)
    np.testing.assert_allclose(d, 0.0, atol=1e-6)


def test_lloyd_reseeds_empty_clusters_from_a_pathological_start(getkey):
    x = jnp.asarray(blobs(n=500, d=2, centres=3, seed=1))
    x = x - jnp.mean(x, axis=0)
    start = jnp.full((3, 2), 1e3)  # every point goes to centre 0; centres 1, 2 are empty
    centres, labels, inertia, _ = jax.jit(_lloyd)(x, start, 100, 0.0)
    assert np.all(np.isfinite(centres))
    assert len(np.unique(np.asarray(labels))) == 3
    ref = KMeans(3, n_init=10, random_state=0).fit(np.asarray(x))
    assert float(inertia) <= 1.02 * ref.inertia_


def test_kmeans_plusplus_seeds_are_data_points_spread_by_d2(getkey):
    two = np.concatenate([np.zeros((50, 3)), np.full((50, 3), 100.0)]).astype(np.float32)
    two = two + 0.01 * np.asarray(jax.random.normal(getkey(), two.shape))
    for trials in (None, 1):
        for _ in range(5):
            c = np.asarray(kmeans_plusplus(getkey(), two, 2, n_local_trials=trials))
            assert np.abs(c[:, None] - two[None]).sum(-1).min(1).max() == 0.0  # rows of data
            assert (c[:, 0] > 50).sum() == 1  # one seed in each blob
    key = getkey()
    np.testing.assert_array_equal(kmeans_plusplus(key, two, 5), kmeans_plusplus(key, two, 5))


def test_soft_assign_is_a_stable_gaussian_posterior(getkey):
    x = np.asarray(jax.random.normal(getkey(), (40, 3)), np.float32)
    c = np.asarray(jax.random.normal(getkey(), (5, 3)), np.float32)
    d2 = ((x[:, None].astype(np.float64) - c[None]) ** 2).sum(-1)
    for scale in (0.7, np.array([0.5, 1.0, 1.5, 0.8, 2.0], np.float32)):
        s = np.broadcast_to(np.asarray(scale, np.float64), (5,))
        logits = -0.5 * d2 / s**2 - 3 * np.log(s)
        ref = np.exp(logits - logits.max(1, keepdims=True))
        ref /= ref.sum(1, keepdims=True)
        w = soft_assign(x, c, scale)
        np.testing.assert_allclose(w, ref, atol=1e-5)
        np.testing.assert_allclose(np.sum(w, 1), 1.0, atol=1e-5)
        np.testing.assert_allclose(jnp.exp(soft_assign(x, c, scale, log=True)), w, atol=1e-6)
    far = x + 1e3  # exp(-huge) underflows everywhere; the log-space form still normalises
    w = soft_assign(far, c, 0.05)
    assert np.all(np.isfinite(w))
    np.testing.assert_allclose(np.sum(w, 1), 1.0, atol=1e-5)
    np.testing.assert_array_equal(jnp.argmax(w, 1), assign(far, c))
    np.testing.assert_array_equal(jax.jit(assign)(x, c), assign(x, c))


def test_kmeans_rejects_bad_input(getkey):
    x = blobs(n=20)
    with pytest.raises(ValueError, match="k:"):
        kmeans(getkey(), x, 0)
    with pytest.raises(ValueError, match="k:.*20"):
        kmeans(getkey(), x, 21)
    with pytest.raises(ValueError, match="data:.*NaN"):
        kmeans(getkey(), np.where(np.arange(20)[:, None] == 3, np.nan, x), 3)
    with pytest.raises(ValueError, match="data:.*shape"):
        kmeans(getkey(), x[0], 3)
    with pytest.raises(ValueError, match="data:.*shape"):
        kmeans(getkey(), x[None], 3)
    with pytest.raises(ValueError, match="key:"):
        kmeans(0, x, 3)
    with pytest.raises(ValueError, match="n_init:"):
        kmeans(getkey(), x, 3, n_init=0)
    with pytest.raises(ValueError, match="tol:"):
        kmeans(getkey(), x, 3, tol=-1.0)
    with pytest.raises(ValueError, match="centres:"):
        assign(x, np.zeros((3, 4)))
    with pytest.raises(ValueError, match="scale:"):
        soft_assign(x, x[:3], 0.0)
    with pytest.raises(ValueError, match="scale:"):
        soft_assign(x, x[:3], np.ones(4))


# --------------------------------------------------------------------------- GMM

TRUE_WEIGHTS = np.array([0.5, 0.3, 0.2])
TRUE_MEANS = np.array([[0.0, 0.0], [5.0, 1.0], [1.0, 6.0]])
TRUE_COVS = np.array(
    [[[1.0, 0.5], [0.5, 1.0]], [[0.5, 0.0], [0.0, 2.0]], [[1.5, -0.7], [-0.7, 1.0]]]
)


def mixture_data(n=1500, seed=0):
    rng = np.random.default_rng(seed)
    comp = rng.choice(3, n, p=TRUE_WEIGHTS)
    z = rng.standard_normal((n, 2))
    chol = np.linalg.cholesky(TRUE_COVS)
    return (TRUE_MEANS[comp] + np.einsum("nij,nj->ni", chol[comp], z)).astype(np.float32)


def mixture_density_scipy(x, weights, means, covs):
    return sum(
        w * multivariate_normal(m, c).pdf(x) for w, m, c in zip(weights, means, covs)
    )


def test_gmm_recovers_a_known_mixture_and_matches_sklearn(getkey):
    x = mixture_data()
    gmm = fit_gmm(getkey(), x, 3)
    order = np.argmin(((TRUE_MEANS[:, None] - np.asarray(gmm.means)[None]) ** 2).sum(-1), 1)
    assert sorted(order) == [0, 1, 2]
    np.testing.assert_allclose(np.asarray(gmm.means)[order], TRUE_MEANS, atol=0.15)
    np.testing.assert_allclose(np.asarray(gmm.weights)[order], TRUE_WEIGHTS, atol=0.03)
    np.testing.assert_allclose(np.asarray(gmm.covariances)[order], TRUE_COVS, atol=0.2)
    np.testing.assert_allclose(float(jnp.sum(gmm.weights)), 1.0, atol=1e-5)
    assert 0 < int(gmm.n_iter) < 100
    ref = SkGaussianMixture(3, covariance_type="full", tol=1e-5, random_state=0).fit(x)
    ref_total = ref.score(x) * len(x)
    assert abs(float(gmm.log_likelihood) - ref_total) <= 0.01 * abs(ref_total)
    np.testing.assert_allclose(float(jnp.sum(gmm.log_prob(x))), float(gmm.log_likelihood),
                               rtol=1e-5)
    np.testing.assert_allclose(float(gmm.bic(x)), ref.bic(x), rtol=0.01)
    p = 3 - 1 + 3 * 2 + 3 * 3
    np.testing.assert_allclose(
        float(gmm.bic(x)), -2 * float(gmm.log_likelihood) + p * np.log(len(x)), rtol=1e-5
    )


@pytest.mark.parametrize("init", ["kmeans++", "random", "means"])
def test_gmm_other_inits_reach_the_same_optimum(getkey, init):
    x = mixture_data()
    start = TRUE_MEANS + 0.5 if init == "means" else init
    base = fit_gmm(getkey(), x, 3)
    other = fit_gmm(getkey(), x, 3, init=start, n_iter=300)
    np.testing.assert_allclose(float(other.log_likelihood), float(base.log_likelihood),
                               rtol=1e-3)


def test_gmm_same_key_same_fit(getkey):
    x = mixture_data(seed=1)
    key = getkey()
    a, b = fit_gmm(key, x, 3), fit_gmm(key, x, 3)
    for u, v in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)):
        np.testing.assert_array_equal(u, v)


def test_bic_selects_the_true_number_of_components(getkey):
    x = mixture_data()
    best, bics = select_k_bic(getkey(), x, range(1, 7))
    assert best == 3
    assert bics.shape == (6,) and np.all(np.isfinite(bics))
    assert int(np.argmin(np.asarray(bics))) == 2


def test_log_prob_and_responsibilities_match_scipy(getkey):
    gmm = GaussianMixture(TRUE_WEIGHTS, TRUE_MEANS, TRUE_COVS)
    x = np.asarray(jax.random.normal(getkey(), (50, 2)), np.float64) * 3 + 2
    ref = mixture_density_scipy(x, TRUE_WEIGHTS, TRUE_MEANS, TRUE_COVS)
    np.testing.assert_allclose(gmm.log_prob(x), np.log(ref), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(gmm.log_prob(x[0]), np.log(ref[0]), rtol=1e-5)
    parts = np.stack(
        [w * multivariate_normal(m, c).pdf(x) for w, m, c in
         zip(TRUE_WEIGHTS, TRUE_MEANS, TRUE_COVS)], axis=1
    )
    np.testing.assert_allclose(gmm.responsibilities(x), parts / ref[:, None], atol=1e-5)
    assert gmm.responsibilities(x[0]).shape == (3,)
    far = np.array([[1e3, -1e3]])  # every density underflows; the log-sum-exp does not
    assert np.all(np.isfinite(gmm.log_prob(far)))
    np.testing.assert_allclose(np.sum(gmm.responsibilities(far)), 1.0, atol=1e-5)


def test_gmm_sample_has_the_mixture_moments(getkey):
    gmm = GaussianMixture(TRUE_WEIGHTS, TRUE_MEANS, TRUE_COVS)
    key = getkey()
    s = gmm.sample(key, 20000)
    assert s.shape == (20000, 2)
    np.testing.assert_array_equal(s, gmm.sample(key, 20000))
    mean = TRUE_WEIGHTS @ TRUE_MEANS
    second = np.einsum("k,kij->ij", TRUE_WEIGHTS,
                       TRUE_COVS + TRUE_MEANS[:, :, None] * TRUE_MEANS[:, None, :])
    np.testing.assert_allclose(np.mean(s, 0), mean, atol=0.06)
    np.testing.assert_allclose(np.cov(np.asarray(s).T), second - np.outer(mean, mean), atol=0.2)


def test_gmm_with_collapsing_components_stays_finite(getkey):
    distinct = np.array([[0.0, 0.0], [4.0, 0.0], [0.0, 4.0]], np.float32)
    x = np.repeat(distinct, 500, axis=0)  # the shape of mixture_data(): compiled already
    gmm = fit_gmm(getkey(), x, 5, reg_covar=1e-3)
    for leaf in (gmm.weights, gmm.means, gmm.covariances, gmm.log_likelihood):
        assert np.all(np.isfinite(leaf))
    np.testing.assert_allclose(float(jnp.sum(gmm.weights)), 1.0, atol=1e-5)
    assert np.all(np.linalg.eigvalsh(np.asarray(gmm.covariances, np.float64)) > 0)
    assert np.all(np.isfinite(gmm.log_prob(x)))


def test_gmm_rejects_bad_input(getkey):
    x = mixture_data(n=30)
    with pytest.raises(ValueError, match="k:"):
        fit_gmm(getkey(), x, 31)
    with pytest.raises(ValueError, match="init:"):
        fit_gmm(getkey(), x, 3, init="em")
    with pytest.raises(ValueError, match="init:"):
        fit_gmm(getkey(), x, 3, init=np.zeros((2, 2)))
    with pytest.raises(ValueError, match="reg_covar:"):
        fit_gmm(getkey(), x, 3, reg_covar=-1.0)
    with pytest.raises(ValueError, match="n_iter:"):
        fit_gmm(getkey(), x, 3, n_iter=0)
    with pytest.raises(ValueError, match="data:.*NaN"):
        fit_gmm(getkey(), np.full((5, 2), np.inf), 2)
    with pytest.raises(ValueError, match="ks:"):
        select_k_bic(getkey(), x, [])
    with pytest.raises(ValueError, match="covariances:"):
        GaussianMixture(TRUE_WEIGHTS, TRUE_MEANS, TRUE_COVS[:2])
    gmm = GaussianMixture(TRUE_WEIGHTS, TRUE_MEANS, TRUE_COVS)
    with pytest.raises(ValueError, match="x:"):
        gmm.log_prob(np.zeros((4, 3)))
    with pytest.raises(ValueError, match="n:"):
        gmm.sample(getkey(), 0)
