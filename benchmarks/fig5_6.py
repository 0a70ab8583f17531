"""Fig 5.6 (Heap 1998, §5.4): how the Fokker-Planck and Markov populations cope with a
sudden shape change, in the global PCA space of the HPDM, over many keys and every change.

The fig5_5 set-up (a training and an unseen test sequence per key, the shape noise of each
tracker chosen by the same validation rule) is run with every frame's population kept, for
the two plain CONDENSATION trackers. For each sudden change, counted from the frame the true
shape has finished changing (`c`), per frame: the population's weighted fraction within `r`
of the true shape's parameters (`r` = 0.3 of the change's jump, the distance between the
true parameters before and after it) and its progress from the old shape to the new,
`1 - median_w |b - b_true| / |b_old - b_true|` (0: still at the old shape; 1: at the new
one). "A new cluster has formed" at the first frame from `c` at which half the weight is
within `r`; a change where that does not happen within `AFTER` frames (or before the next
change) counts as that many frames. Intervals: 95% bootstrap over changes.

The thesis: the Markov population forms a new cluster within about 10 frames; the
Fokker-Planck one is only about half-way after 20.

Usage: python benchmarks/fig5_6.py [--quick] [--keys N] [--json PATH] [--plot PATH] [--seed S]
"""

from __future__ import annotations

import time

import _claims
import _common
import fig5_5
import jax
import numpy as np

from jaxshape import track

RADIUS_FRACTION = 0.3
AFTER = 25
TRACKERS = ("Fokker-Planck", *fig5_5.MARKOVS)


def weights_of(log_w: np.ndarray) -> np.ndarray:
    w = np.exp(log_w - np.max(log_w, axis=-1, keepdims=True))
    return w / np.sum(w, axis=-1, keepdims=True)


def weighted_median(x: np.ndarray, w: np.ndarray) -> float:
    order = np.argsort(x)
    cw = np.cumsum(w[order])
    return float(x[order][np.searchsorted(cw, 0.5 * cw[-1])])


def change_course(states, log_w, b_true, c: int, stop: int, b_old) -> dict:
    """Weight within `r` and progress per frame from the completed change `c` to `stop`."""
    jump = float(np.linalg.norm(b_true[min(c + 2, stop - 1)] - b_old))
    r = RADIUS_FRACTION * jump
    inside, progress = [], []
    for f in range(c, stop):
        b = states[f, :, track.POSE_DIM:]
        w = weights_of(log_w[f])
        d = np.linalg.norm(b - b_true[f], axis=1)
        inside.append(float(np.sum(w * (d <= r))))
        base = np.linalg.norm(b_old - b_true[f])
        progress.append(1.0 - weighted_median(d, w) / base if base > 0 else np.nan)
    formed = np.flatnonzero(np.asarray(inside) >= 0.5)
    return {"jump": jump, "weight_within_r": inside, "progress": progress,
            "frames_to_cluster": float(formed[0]) if formed.size else float(stop - c),
            "formed": bool(formed.size),
            "progress_after_10": progress[10] if len(progress) > 10 else None,
            "progress_after_20": progress[20] if len(progress) > 20 else None}


def analyse(key_run: dict) -> dict:
    """Every usable change of one key's run (its true parameters known on both sides)."""
    te = key_run["test"]
    b_true = np.asarray(te["s_true"])[:, track.POSE_DIM:]
    done = [int(c) for c in te["done"]]
    T = len(b_true)
    out = {n: [] for n in TRACKERS}
    for i, c in enumerate(done):
        stop = min(T, c + AFTER + 1, done[i + 1] if i + 1 < len(done) else T)
        before = c - 1 - fig5_5.data.SUDDEN_FRAMES
        if before < 0 or stop - c < 5 or not np.isfinite(b_true[before]).all():
            continue
        for n in TRACKERS:
            res = key_run["trackers"][n]["result"]
            out[n].append(change_course(np.asarray(res.states), np.asarray(res.log_weights),
                                        b_true, c, stop, b_true[before]))
    return out


def claims(changes: dict, n_keys: int, quick: bool) -> list[dict]:
    """The thesis's Fig 5.6 claims from the per-change courses of the trackers (each Markov
    variant present against Fokker-Planck)."""
    fp = changes["Fokker-Planck"]
    tested = (not quick and n_keys >= fig5_5.MIN_KEYS
              and len(fp) >= fig5_5.MIN_CHANGES)
    size = f"{n_keys} keys, {len(fp)} changes"
    p20 = _claims.mean_interval([c["progress_after_20"] for c in fp
                                 if c["progress_after_20"] is not None])
    out = [_claims.claim("the Fokker-Planck population is only about half-way after 20 frames",
                         "~0.5", p20[0], interval=p20[1:], held=0.25 <= p20[0] <= 0.75,
                         tested=tested,
                         note=f"mean progress from the old shape to the new 20 frames after the "
                              f"change (held within 0.25-0.75); {size}")]
    for name in fig5_5.MARKOVS:
        if name not in changes:
            continue
        mk = changes[name]
        label = f"{name} (eq 5.4)" if name == "Markov" else name
        m = _claims.mean_interval([c["frames_to_cluster"] for c in mk])
        d = _claims.paired_interval([c["frames_to_cluster"] for c in mk],
                                    [c["frames_to_cluster"] for c in fp])
        out += [
            _claims.claim(f"the {label} population forms a new cluster within about 10 frames",
                          "~10 frames", m[0], interval=m[1:], held=m[2] <= 12, tested=tested,
                          note="mean frames from the completed change to half the weight "
                               "within r (held if the interval's top is at most 12)"),
            _claims.claim(f"the {label} population re-clusters faster than the Fokker-Planck one",
                          "Markov faster", d[0], interval=d[1:], held=d[2] < 0, tested=tested,
                          note="mean paired difference in frames to a new cluster (Markov - "
                               "Fokker-Planck; held if the interval is below 0)"),
        ]
    return out


def plot(path, ex):
    """The populations around the first key's first completed change."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s_true = np.asarray(ex["test"]["s_true"])
    c = int(ex["test"]["done"][0])
    snaps = [f for f in range(c - 5, c + 21, 5) if 0 <= f < len(s_true)]
    b_train = ex["train"]["b"]
    fig, axes = plt.subplots(1 + len(TRACKERS), len(snaps),
                             figsize=(2.4 * len(snaps), 2.4 * (1 + len(TRACKERS))))
    for j, f in enumerate(snaps):
        axes[0, j].imshow(ex["test"]["frames"][f], cmap="gray")
        axes[0, j].set_title(f"frame {f}", fontsize=8)
        axes[0, j].axis("off")
        for i, name in enumerate(TRACKERS):
            ax = axes[i + 1, j]
            res = ex["trackers"][name]["result"]
            b = np.asarray(res.states)[f, :, track.POSE_DIM:]
            w = weights_of(np.asarray(res.log_weights)[f])
            ax.scatter(b_train[:, 0], b_train[:, 1], s=1, c="0.85")
            ax.scatter(b[:, 0], b[:, 1], s=4 + 200 * w, c="tab:blue", alpha=0.5)
            ax.plot(*s_true[f, track.POSE_DIM:track.POSE_DIM + 2], "r+", ms=10, mew=2)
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
    p = _common.parser(__doc__.splitlines()[0])
    p.add_argument("--keys", type=int, help="keys (training + test sequence pairs)")
    args = p.parse_args()
    sz = fig5_5.sizes(args.quick)
    n_keys = args.keys or sz["n_keys"]
    t0 = time.perf_counter()
    noise, keys = fig5_5.experiment(jax.random.key(args.seed), sz, n_keys, TRACKERS,
                                    keep_populations=True)
    changes = {n: [] for n in TRACKERS}
    for k in keys:
        for n, cs in analyse(k).items():
            changes[n].extend(cs)
    rows = []
    for n, cs in changes.items():
        f = _claims.mean_interval([c["frames_to_cluster"] for c in cs])
        p10 = _claims.mean_interval([c["progress_after_10"] for c in cs
                                     if c["progress_after_10"] is not None])
        p20 = _claims.mean_interval([c["progress_after_20"] for c in cs
                                     if c["progress_after_20"] is not None])
        rows.append([n, f"{f[0]:.1f} [{f[1]:.1f}, {f[2]:.1f}]",
                     f"{np.mean([c['formed'] for c in cs]):.2f}",
                     f"{p10[0]:.2f} [{p10[1]:.2f}, {p10[2]:.2f}]",
                     f"{p20[0]:.2f} [{p20[1]:.2f}, {p20[2]:.2f}]"])
    print(f"{n_keys} keys, {len(changes['Fokker-Planck'])} changes; shape noise: Fokker-Planck "
          f"shape_sd {noise['fp_shape_sd']}, Markov spread {noise['markov_spread']}")
    print(_common.table(rows, ["propagation", "frames to a new cluster", "formed",
                               "progress +10", "progress +20"]))
    cl = _claims.report(claims(changes, n_keys, args.quick))
    _common.write_json(args.json, {
        "experiment": "fig5_6", "quick": args.quick, "sizes": sz, "n_keys": n_keys,
        "noise": noise, "claims": cl,
        "changes": {n: [{k: v for k, v in c.items()} for c in cs]
                    for n, cs in changes.items()},
        "seconds_total": time.perf_counter() - t0})
    if args.plot:
        plot(args.plot, keys[0])


if __name__ == "__main__":
    main()
