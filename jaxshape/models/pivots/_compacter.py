"""The 'compacter' mapping algorithm: pivots at existing landmarks (Heap 1998, §3.3.1).

The best mapping is the one whose hybrid PDM is most *compact*, i.e. has the smallest sum of
eigenvalues. Trying every mapping is exponential, so the thesis grows a mapping greedily from
a *base set* of stable landmarks: each further landmark is tried Cartesian and polar about
every base landmark it keeps a near-constant distance from, and takes whichever mapping gives
the smallest eigenvalue sum of the PCA of the base set plus itself; then it joins the base
set, so that later landmarks may pivot about it.

The eigenvalue sum of a PCA is the trace of its covariance matrix, i.e. the sum of the
variances of the individual coordinates `q`. The base set's coordinates are the same under
every candidate for landmark `a`, so comparing eigenvalue sums is comparing `a`'s own
`q`-variance, `Var(q_{2a-1}) + Var(q_{2a})`, and that is what we compute, for all candidates
of one landmark at once (`_candidate_variances`).
"""

from __future__ import annotations

import equinox as eqx
import jax
import numpy as np

from ..._validation import ArrayIn, check_points, check_positive_float
from ...geometry import procrustes
from .._mapping import CARTESIAN, CYLINDRICAL, KIND_NAMES, POLAR, SPHERICAL, HybridMapping
from ._size import model_size


class CompacterResult(eqx.Module):
    """The output of `compacter`.

    **Fields:**
    - `mapping`: the `HybridMapping`, calibrated (`R_p`, angle ranges) on the aligned training
      set. `HybridPDM.fit` calibrates it again on whatever alignment it uses.
    - `base_set`: the landmarks of the initial base set (step 1), ascending.
    - `order`: every landmark in the order it was assigned: the base set, then the landmarks
      as step 3 added them, then those left over (mapped Cartesian).
    - `eigenvalue_sum`: the sum of the eigenvalues of the `q`-space PCA under `mapping` on
      the aligned training set (sample covariance, divisor `E - 1`, as `HybridPDM` uses).
    - `model_size`: the size the thresholds were multiplied by (`model_size` of the mean).
    """

    mapping: HybridMapping
    base_set: tuple[int, ...]
    order: tuple[int, ...]
    eigenvalue_sum: float
    model_size: float


def _mean_triangle_area(x, i, j, others):
    """Mean over examples of the area of triangle `(x_i, x_j, x_k)` for each `k` in `others`."""
    u = x[:, j] - x[:, i]                       # (E, 3)
    v = x[:, others] - x[:, i][:, None]         # (E, K, 3)
    return 0.5 * np.linalg.norm(np.cross(u[:, None], v), axis=-1).mean(axis=0)


def _candidate_variances(aligned, a, kinds, refs, dim, n_pad):
    """`a`'s summed `q`-variance under each candidate polar mapping, all at once.

    Every candidate `k` becomes a small independent configuration `[a, c_k, a_k(, b_k)]` in one
    packed `HybridMapping` (landmark `m k` polar about `m k + 1`, ...), so the mapping's own
    `calibrate` (arc-length scale `R_p` = mean distance, §3.2.1; angle range by the smaller
    s.d., §3.2.2) and `forward` do the work for every candidate in one vectorised pass.
    """
    n_cand = len(kinds)
    # padded to one size per training set, so the eager mapping code compiles its primitives
    # once; the padding repeats the first candidate
    kinds = list(kinds) + [kinds[0]] * (n_pad - n_cand)
    refs = list(refs) + [refs[0]] * (n_pad - n_cand)
    m = len(refs[0]) + 1
    idx = np.concatenate([np.full((n_pad, 1), a), np.asarray(refs)], axis=1).reshape(-1)
    points = aligned[:, idx]
    spec = {}
    for k, (kind, r) in enumerate(zip(kinds, refs)):
        base = m * k
        refs_k = tuple(base + 1 + i for i in range(len(r)))
        spec[base] = refs_k if dim == 2 else (KIND_NAMES[kind], *refs_k)
    packed = HybridMapping.create(len(idx), spec, dim=dim).calibrate(points)
    q = np.asarray(jax.vmap(packed.forward)(points), np.float64)[:, ::m]   # (E, K, d)
    return q.var(axis=0, ddof=1).sum(axis=-1)[:n_cand]


def compacter(
    shapes: ArrayIn,
    *,
    base_threshold: float = 0.05,
    distance_sd_threshold: float = 0.04,
    weights: ArrayIn | None = None,
) -> CompacterResult:
    """Design a hybrid mapping with pivots at existing landmarks (Heap 1998, §3.3.1).

    1. Align the training set (generalised Procrustes with `weights`) and find its mean.
       The *base set* is the landmarks whose mean displacement from their mean position is
       below `base_threshold` times the model size (`model_size`; 0.05 in the thesis, its
       footnote 1). Should fewer than `d` landmarks pass (`d` = 2 or 3), the `d` most stable
       ones are taken, since a base set needs that many to define axes.
    2. Base landmarks are Cartesian. Each gets an *axis reference partner*: the base landmark
       at the largest mean distance from it ("provides the most stable axes"); in 3D also a
       secondary partner, the base landmark maximising the mean area of the triangle it makes
       with the landmark and its first partner (Fig 3.12 needs three references).
    3. Go through the unassigned landmarks in index order. For landmark `a`, the candidate
       centres are the base landmarks `b` whose distance to `a` varies little over the
       training set: its standard deviation is below `distance_sd_threshold` times the model
       size. (The thesis thresholds the *variance* of the distance against a fixed value;
       a variance is in px² while the threshold is a fraction of a size in px, so we compare
       the s.d.) If there is none, `a` is left for a later pass (it may pivot about a
       landmark not yet in the base set). Otherwise `a` is tried Cartesian and polar about
       each candidate `b`, angles from `b`'s axis partner (3D: cylindrical and spherical,
       in the frame of `b`'s two partners), and takes the mapping with the smallest
       eigenvalue sum of the PCA of the base set plus `a`, which is the one with the smallest
       `q`-variance of `a` itself (see the module docstring); `q` uses the arc-length scale
       `R_p` and the angle-range rule of §3.2.1-3.2.2 exactly as `HybridMapping.calibrate`
       does. Then `a` joins the base set. Its own axis partner, for landmarks that later
       pivot about it, is its centre if it went polar (so their angles are measured against
       the part `a` lies on, as in the lamp of Fig 3.1), otherwise the base landmark at the
       largest mean distance; in 3D the secondary partner maximises the mean triangle area.
       Passes repeat until one assigns nothing; the rest are Cartesian.

    Every centre and axis reference is assigned before the landmark that uses it, so the
    mapping has no cycle.

    **Arguments:**
    - `shapes`: `(E, N, d)` training shapes, `d` in {2, 3}, `E >= 3`.
    - `base_threshold`: base-set threshold as a fraction of the model size.
    - `distance_sd_threshold`: pivot-candidate threshold on the s.d. of the distance, as a
      fraction of the model size.
    - `weights`: optional `(N,)` landmark weights for the alignment (default uniform, as
      `HybridPDM.fit(..., weights=None)` aligns).

    **Returns:** a `CompacterResult(mapping, base_set, order, eigenvalue_sum, model_size)`.
    """
    shapes = check_points(shapes, "shapes", rank=3)
    e, n, dim = shapes.shape
    if e < 3:
        raise ValueError(f"shapes: expected at least 3 examples, got {e}")
    if n < dim + 1:
        raise ValueError(f"shapes: expected at least {dim + 1} landmarks in {dim}D, got {n}")
    base_threshold = check_positive_float(base_threshold, "base_threshold")
    distance_sd_threshold = check_positive_float(distance_sd_threshold, "distance_sd_threshold")
    gpa = procrustes(shapes, weights)
    aligned_j, mean = gpa.aligned, gpa.mean
    aligned = np.asarray(aligned_j, np.float64)
    size = model_size(mean)

    # 1. the base set
    displacement = np.linalg.norm(aligned - aligned.mean(axis=0), axis=-1).mean(axis=0)
    stable = np.flatnonzero(displacement < base_threshold * size)
    if stable.size < dim:
        stable = np.sort(np.argsort(displacement, kind="stable")[:dim])
    base_set = tuple(int(i) for i in stable)

    dist = np.linalg.norm(aligned[:, :, None] - aligned[:, None, :], axis=-1)   # (E, N, N)
    mean_dist = dist.mean(axis=0)
    dist_sd = dist.std(axis=0)

    partner: dict[int, int] = {}
    partner2: dict[int, int] = {}

    def second_partner(i, j, pool):
        pool = np.asarray([k for k in pool if k not in (i, j)])
        return int(pool[np.argmax(_mean_triangle_area(aligned, i, j, pool))])

    for i in base_set:
        others = [j for j in base_set if j != i]
        partner[i] = int(others[int(np.argmax(mean_dist[i, others]))])
        if dim == 3:
            partner2[i] = second_partner(i, partner[i], base_set)

    # 2-3. grow the base set
    kind = [CARTESIAN] * n
    refs: dict[int, tuple[int, ...]] = {}
    members = list(base_set)
    order = list(base_set)
    unassigned = [i for i in range(n) if i not in base_set]
    polar_kinds = (POLAR,) if dim == 2 else (CYLINDRICAL, SPHERICAL)
    threshold = distance_sd_threshold * size
    n_pad = 1 << (len(polar_kinds) * n - 1).bit_length()
    progress = True
    while progress and unassigned:
        progress = False
        for a in list(unassigned):
            pool = np.asarray(members)
            centres = pool[dist_sd[a, pool] < threshold]
            if centres.size == 0:
                continue
            cand_kinds, cand_refs = [], []
            for k in polar_kinds:
                for b in centres:
                    b = int(b)
                    cand_kinds.append(k)
                    cand_refs.append((b, partner[b]) if dim == 2 else (b, partner[b], partner2[b]))
            var_polar = _candidate_variances(aligned, a, cand_kinds, cand_refs, dim, n_pad)
            var_cartesian = aligned[:, a].var(axis=0, ddof=1).sum()
            best = int(np.argmin(var_polar))
            if var_polar[best] < var_cartesian:
                kind[a], refs[a] = cand_kinds[best], cand_refs[best]
                partner[a] = cand_refs[best][0]
            else:
                partner[a] = int(pool[int(np.argmax(mean_dist[a, pool]))])
            if dim == 3:
                partner2[a] = second_partner(a, partner[a], members)
            members.append(a)
            order.append(a)
            unassigned.remove(a)
            progress = True
    order.extend(unassigned)

    spec = {p: (refs[p] if dim == 2 else (KIND_NAMES[kind[p]], *refs[p])) for p in refs}
    mapping = HybridMapping.create(n, spec, dim=dim).calibrate(aligned_j)
    q = np.asarray(jax.vmap(mapping.forward)(aligned_j), np.float64)
    total = float(q.reshape(e, -1).var(axis=0, ddof=1).sum())
    return CompacterResult(mapping, base_set, tuple(order), total, size)

