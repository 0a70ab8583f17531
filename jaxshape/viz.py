"""Figures (matplotlib): modes of variation, variance-captured curves, an HPDM's shape space
with its patches, a transition matrix, and per-frame tracking curves."""

from __future__ import annotations

import os

import numpy as np


def _pyplot():
    # no backend is forced: matplotlib falls back to Agg where there is no display, and a
    # notebook keeps its inline backend so the figures show
    import matplotlib.pyplot as plt

    return plt


def draw_shape(ax, shape, edges=None, *, color="k", alpha=1.0, lw=1.0, marker=None):
    """Draw one 2D shape: its edges if given, else the landmarks joined in order. y down."""
    s = np.asarray(shape)
    if edges is None:
        ax.plot(s[:, 0], s[:, 1], color=color, alpha=alpha, lw=lw, marker=marker, ms=2)
    else:
        for i, j in edges:
            ax.plot(s[[i, j], 0], s[[i, j], 1], color=color, alpha=alpha, lw=lw)
        if marker:
            ax.plot(s[:, 0], s[:, 1], ls="", marker=marker, ms=2, color=color, alpha=alpha)


def plot_modes(models: dict, n_modes: int = 4, edges=None, n_sd: float = 2.0, path=None):
    """Modes of variation at `±n_sd` s.d. (Heap 1998, Figs 3.3-3.5): one row per model, one
    column per mode; the mean is drawn darkest. Saves to `path` when given; returns the
    figure."""
    plt = _pyplot()
    fig, axes = plt.subplots(len(models), n_modes, figsize=(2.6 * n_modes, 2.6 * len(models)),
                             squeeze=False)
    steps = np.linspace(-n_sd, n_sd, 5)
    for row, (name, model) in enumerate(models.items()):
        for col in range(n_modes):
            ax = axes[row, col]
            ax.set_aspect("equal")
            ax.invert_yaxis()
            ax.set_xticks([])
            ax.set_yticks([])
            if col >= model.n_params:
                ax.set_title(f"{name}: -", fontsize=8)
                continue
            shapes = np.asarray(model.mode_shapes(col, tuple(steps)))
            for k, s in enumerate(shapes):
                mean = k == len(steps) // 2
                draw_shape(ax, s, edges, alpha=1.0 if mean else 0.35, lw=1.6 if mean else 0.8,
                           color="k" if mean else "tab:blue")
            ax.set_title(f"{name}: mode {col + 1}", fontsize=8)
    fig.tight_layout()
    if path is not None:
        save_figure(fig, path)
    return fig


def plot_variance_curves(curves: dict, path=None, max_modes: int = 10, ylabel=None):
    """Cumulative proportion of deviation captured against number of modes (Fig 3.6)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5, 3.6))
    for name, curve in curves.items():
        c = np.asarray(curve)[: max_modes + 1]
        ax.plot(np.arange(len(c)), c, marker="o", ms=3, label=name)
    ax.set_xlabel("number of modes")
    ax.set_ylabel(ylabel or "proportion of total deviation captured")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    if path is not None:
        save_figure(fig, path)
    return fig


def plot_shape_space(hpdm, b, path=None, dims=(0, 1), n_sd: float = 2.0):
    """An HPDM's shape space in two global modes `dims` (Heap 1998, Figs 4.6-4.8): the
    training parameters `b` `(E, t)` as dots coloured by their nearest patch, and each patch
    as the ellipse of its local PCA at `n_sd` s.d. projected onto those modes
    (`P_i diag(λ_i) P_iᵀ` restricted to `dims`), its origin marked."""
    plt = _pyplot()
    b = np.asarray(b, np.float64)
    i, j = dims
    p = hpdm.patches
    origin, axes = np.asarray(p.origin), np.asarray(p.axes)
    var = np.asarray(p.variances) * np.asarray(p.mask)
    nearest = np.argmin(((b[:, None, :] - origin[None]) ** 2).sum(-1), axis=1)
    cmap = plt.get_cmap("tab20")
    fig, ax = plt.subplots(figsize=(5.5, 4.6))
    ax.scatter(b[:, i], b[:, j], s=4, c=[cmap(n % 20) for n in nearest], alpha=0.6, lw=0)
    angle = np.linspace(0.0, 2.0 * np.pi, 80)
    circle = np.stack([np.cos(angle), np.sin(angle)])
    for n in range(p.k):
        cov = (axes[n] * var[n]) @ axes[n].T
        cov2 = cov[np.ix_((i, j), (i, j))]
        w, v = np.linalg.eigh(cov2)
        ring = origin[n, [i, j], None] + n_sd * (v * np.sqrt(np.maximum(w, 0.0))) @ circle
        ax.plot(ring[0], ring[1], color=cmap(n % 20), lw=1.0)
        ax.plot(*origin[n, [i, j]], "k+", ms=5)
    ax.set_xlabel(f"global mode {i + 1}")
    ax.set_ylabel(f"global mode {j + 1}")
    ax.set_title(f"shape space: {len(b)} training shapes, {p.k} patches", fontsize=9)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    if path is not None:
        save_figure(fig, path)
    return fig


def plot_transition_matrix(transition, path=None):
    """A patch-to-patch transition matrix `T` (eq 5.2) as an image, rows the source patch."""
    plt = _pyplot()
    t = np.asarray(transition)
    fig, ax = plt.subplots(figsize=(4.8, 4.2))
    im = ax.imshow(t, cmap="viridis", vmin=0.0, vmax=max(float(t.max()), 1e-12))
    fig.colorbar(im, ax=ax, label="P(next patch | patch)")
    ax.set_xlabel("next patch")
    ax.set_ylabel("patch")
    ax.set_title(f"Markov transition matrix ({t.shape[0]} patches)", fontsize=9)
    fig.tight_layout()
    if path is not None:
        save_figure(fig, path)
    return fig


def plot_tracking(curves: dict, path=None, changes=(), threshold: float | None = None):
    """Per-frame curves of several trackers: `curves` maps a tracker's name to a dict with
    `"fitness"` and optionally `"error_px"` `(T,)`; one panel each, sudden `changes` as grey
    lines, the error `threshold` dashed."""
    plt = _pyplot()
    has_error = any("error_px" in c for c in curves.values())
    fig, axes = plt.subplots(2 if has_error else 1, 1, figsize=(9, 5.5 if has_error else 3),
                             sharex=True, squeeze=False)
    axes = axes[:, 0]
    for name, c in curves.items():
        axes[0].plot(np.asarray(c["fitness"]), lw=1, label=name)
        if has_error and "error_px" in c:
            axes[1].plot(np.asarray(c["error_px"], np.float64), lw=1, label=name)
    axes[0].set_ylabel("fitness")
    if has_error:
        axes[1].set_ylabel("contour error (px)")
        if threshold is not None:
            axes[1].axhline(threshold, color="k", ls="--", lw=0.8)
    for ax in axes:
        for c in changes:
            ax.axvline(c, color="0.85", lw=0.8, zorder=0)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("frame")
    axes[0].legend(fontsize=8, ncol=4)
    fig.tight_layout()
    if path is not None:
        save_figure(fig, path)
    return fig


def save_figure(fig, path) -> None:
    """Save a figure atomically (a temporary file renamed), then close it."""
    from .io.internal import atomic_write

    ext = os.path.splitext(str(path))[1].lstrip(".") or "png"
    with atomic_write(path, "wb") as f:
        fig.savefig(f, format=ext, dpi=110)
    _pyplot().close(fig)
