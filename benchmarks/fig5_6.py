"""Fig 5.6 (Heap 1998, §5.4): how the Fokker-Planck and Markov populations cope with a
sudden shape change, in the first two dimensions of global PCA space.

The fig5_5 experiment is run with every frame's population kept; the change studied is the
test sequence's change with the largest jump in true shape parameters. Around it, per frame:
the population's weighted fraction within `r` of the true shape's parameters (`r` = 0.3 of
the jump's size, measured in the global PCA space), and its progress from the old shape to
the new, `1 - median_w |b - b_true| / |b_old - b_true|` (0: still at the old shape; 1: at the
new one). "A cluster has formed" at the first frame at which half the weight is within `r`.

The thesis: the Markov population forms a new cluster within about 10 frames; the
Fokker-Planck one is only about half-way after 20.

Usage: python benchmarks/fig5_6.py [--quick] [--json PATH] [--plot PATH] [--seed S]
"""

from __future__ import annotations

import time

import _common
import fig5_5
import jax
import numpy as np

from jaxshape import track

RADIUS_FRACTION = 0.3
AFTER = 25


def weights_of(log_w: np.ndarray) -> np.ndarray:
    w = np.exp(log_w - np.max(log_w, axis=-1, keepdims=True))
    return w / np.sum(w, axis=-1, keepdims=True)


def weighted_median(x: np.ndarray, w: np.ndarray) -> float:
    order = np.argsort(x)
    cw = np.cumsum(w[order])
    return float(x[order][np.searchsorted(cw, 0.5 * cw[-1])])


def analyse(ex: dict) -> dict:
    b_true = ex["s_true"][:, track.POSE_DIM:]
    changes = ex["test"]["changes"]
    T = len(b_true)
    usable = [c for c in changes if c >= 2 and c + 6 < T]
    jumps = [np.linalg.norm(np.nanmean(b_true[c + 3:c + 6], 0) - b_true[c - 1]) for c in usable]
    c = int(usable[int(np.nanargmax(jumps))])
    b_old = b_true[c - 1]
    jump = float(np.nanmax(jumps))
    r = RADIUS_FRACTION * jump
    frames = np.arange(c - 3, min(T, c + AFTER + 1))
    out = {"change_frame": c, "jump": jump, "radius": r, "frames": frames.tolist(),
           "trackers": {}}
    for name in ("Fokker-Planck", "Markov"):
        res = ex["trackers"][name]["result"]
        states = np.asarray(res.states)
        w_all = weights_of(np.asarray(res.log_weights))
        inside, progress = [], []
        for f in frames:
            b = states[f, :, track.POSE_DIM:]
            w = w_all[f]
            d = np.linalg.norm(b - b_true[f], axis=1)
            inside.append(float(np.sum(w * (d <= r))))
            base = np.linalg.norm(b_old - b_true[f])
            progress.append(1.0 - weighted_median(d, w) / base if base > 0 else np.nan)
        inside = np.array(inside)
        after = frames >= c
        formed = np.flatnonzero(after & (inside >= 0.5))
        out["trackers"][name] = {
            "weight_within_r": inside.tolist(), "progress": progress,
            "frames_to_cluster": int(frames[formed[0]] - c) if formed.size else None,
            "progress_after_10": _at(frames, progress, c + 10),
            "progress_after_20": _at(frames, progress, c + 20)}
    return out


def _at(frames, values, f):
    i = np.flatnonzero(frames == f)
    return float(values[i[0]]) if i.size else None


def plot(path, ex, an):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    c = an["change_frame"]
    snaps = [f for f in range(c - 5, c + 21, 5) if 0 <= f < len(ex["s_true"])]
    b_train = ex["train"]["b"]
    fig, axes = plt.subplots(3, len(snaps), figsize=(2.4 * len(snaps), 7.2))
    for j, f in enumerate(snaps):
        axes[0, j].imshow(ex["test"]["frames"][f], cmap="gray")
        axes[0, j].set_title(f"frame {f}", fontsize=8)
        axes[0, j].axis("off")
        for i, name in enumerate(("Fokker-Planck", "Markov")):
            ax = axes[i + 1, j]
            res = ex["trackers"][name]["result"]
            b = np.asarray(res.states)[f, :, track.POSE_DIM:]
            w = weights_of(np.asarray(res.log_weights)[f])
            ax.scatter(b_train[:, 0], b_train[:, 1], s=1, c="0.85")
            ax.scatter(b[:, 0], b[:, 1], s=4 + 200 * w, c="tab:blue", alpha=0.5)
            ax.plot(*ex["s_true"][f, track.POSE_DIM:track.POSE_DIM + 2], "r+", ms=10, mew=2)
            ax.set_xticks([])
            ax.set_yticks([])
            if j == 0:
                ax.set_ylabel(name, fontsize=9)
    fig.suptitle(f"Fig 5.6: populations around the change at frame {c} (b1, b2; red: truth)",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main():
    args = _common.parser(__doc__.splitlines()[0]).parse_args()
    sz = fig5_5.sizes(args.quick)
    t0 = time.perf_counter()
    ex = fig5_5.experiment(jax.random.key(args.seed), sz, keep_populations=True)
    an = analyse(ex)
    rows = [[n, r["frames_to_cluster"], _fmt(r["progress_after_10"]),
             _fmt(r["progress_after_20"])] for n, r in an["trackers"].items()]
    print(f"change at frame {an['change_frame']} (jump {an['jump']:.1f} in b; r = "
          f"{an['radius']:.1f})")
    print(_common.table(rows, ["propagation", "frames to a new cluster", "progress +10",
                               "progress +20"]))
    an.update({"sizes": sz, "seconds_total": time.perf_counter() - t0,
               "machine": _common.machine()})
    _common.write_json(args.json, an)
    if args.plot:
        plot(args.plot, ex, an)


def _fmt(v):
    return "-" if v is None else f"{v:.2f}"


if __name__ == "__main__":
    main()
