"""Choosing the number of HPDM patches automatically (beyond the thesis: §4.3.1 step 3 says
"it seems likely that it would be possible to find a sensible value for k automatically")."""

from __future__ import annotations

import equinox as eqx
import jax
import numpy as np

from .._validation import ArrayIn, check_key, check_points
from ..geometry import procrustes
from ..models import HPDM, PDM, select_k_bic
from ._metrics import accuracy

CRITERIA = ("holdout", "bic")


class PatchChoice(eqx.Module):
    """`k` the chosen number of patches; `ks` the candidates; `scores` each candidate's
    score (held-out accuracy error D̂ in %, or the mixture's BIC), lower is better."""

    k: int
    ks: tuple[int, ...]
    scores: np.ndarray


def select_patches(
    key, shapes: ArrayIn, ks, *, criterion: str = "holdout", holdout: float = 0.2, **fit_kwargs
) -> PatchChoice:
    """Choose `k` for `HPDM.fit`.

    - `criterion="holdout"`: fit an HPDM for each `k` on a random `1 - holdout` of the shapes
      and score it by the accuracy error D̂ (eqs 4.8-4.9) on the held-out shapes, which are
      valid but unseen: too few patches cut corners off the valid region, too many patches
      are too small to hold unseen shapes (Fig 4.12's accuracy minimum). The `k` with the
      lowest held-out error wins.
    - `criterion="bic"`: fit a Gaussian mixture with `k` components in the global PCA space
      (the `patch_learner="gmm"` patches) and keep the `k` of lowest BIC.

    `fit_kwargs` go to `HPDM.fit` (e.g. `overlap`, `variance`).
    """
    key = check_key(key)
    shapes = check_points(shapes, "shapes", rank=3)
    if criterion not in CRITERIA:
        raise ValueError(f"criterion: expected one of {CRITERIA}, got {criterion!r}")
    ks = tuple(int(k) for k in ks)
    if not ks or min(ks) < 1:
        raise ValueError(f"ks: expected positive candidate patch counts, got {ks!r}")
    e = shapes.shape[0]
    k_split, k_fit = jax.random.split(key)
    if criterion == "bic":
        aligned = procrustes(shapes).aligned if fit_kwargs.get("align", True) else shapes
        space = PDM.fit(aligned, fit_kwargs.get("variance", 0.9), align=False)
        best, bics = select_k_bic(k_fit, jax.vmap(space.to_params)(aligned), ks)
        return PatchChoice(int(best), ks, np.asarray(bics))
    n_val = max(1, int(round(holdout * e)))
    order = np.asarray(jax.random.permutation(k_split, e))
    val, train = shapes[order[:n_val]], shapes[order[n_val:]]
    if max(ks) > train.shape[0]:
        raise ValueError(f"ks: {max(ks)} patches but only {train.shape[0]} training shapes")
    scores = []
    for k in ks:
        model = HPDM.fit(jax.random.fold_in(k_fit, k), train, k=k, **fit_kwargs)
        scores.append(float(accuracy(model, val).percent))
    scores = np.asarray(scores)
    return PatchChoice(ks[int(np.argmin(scores))], ks, scores)
