"""Figures (matplotlib, Agg backend): modes of variation and variance-captured curves."""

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


def save_figure(fig, path) -> None:
    """Save a figure atomically (a temporary file renamed), then close it."""
    from .io import atomic_write

    ext = os.path.splitext(str(path))[1].lstrip(".") or "png"
    with atomic_write(path, "wb") as f:
        fig.savefig(f, format=ext, dpi=110)
    _pyplot().close(fig)
