"""Fig 5.5 (Heap 1998, §5.4, Figs 5.3-5.5): ASM, untrained Fokker-Planck CONDENSATION and
Markov CONDENSATION on an unseen hand sequence with a sudden shape change about every 30
frames.

Set-up (`_hand_tracking`): an HPDM of 20 patches and the Markov transition matrix learned
from a continuous rendered training sequence of smooth and sudden gesture changes through
the automatic pipeline (100 landmarks); the test sequence comes from another key. Every
tracker starts from the first frame's true state. ASM: `fit.asm_track` (each frame from the
last). CONDENSATION: `track.Condensation` with the untrained Fokker-Planck dynamics (zero
velocity, a Gaussian spread, as the thesis's comparison) or the Markov dynamics of eq 5.4,
the same particle count, likelihood, pose noise and HPDM constraint for both. The thesis
plotted the modal fitness (§5.4 footnote 3); the ground-truth contour error is added here
(the thesis had none): per frame, the fraction of frames tracked within the threshold, and
the frames to recover after each change (back under the threshold for 3 frames).

The thesis: ASM cannot follow the changes, untrained Fokker-Planck partly recovers, Markov
CONDENSATION quickly returns to full fitness.

Usage: python benchmarks/fig5_5.py [--quick] [--json PATH] [--plot PATH] [--seed S]
"""

from __future__ import annotations

import time

import _common
import _hand_tracking as H
import jax
import jax.numpy as jnp
import numpy as np

from jaxshape import fit, pipeline, track

THRESHOLD_PX = 3.0
POSE_SD = pipeline.POSE_SD
LIKELIHOOD = pipeline.LIKELIHOOD


def sizes(quick: bool) -> dict:
    if quick:
        return {"n_train": 300, "n_test": 45, "n_particles": 100}
    return {"n_train": 1200, "n_test": 300, "n_particles": 300}


def condensation(model, dynamics, n: int, **kw) -> track.Condensation:
    return track.Condensation(model, dynamics, n_particles=n, closed=False, **LIKELIHOOD, **kw)


def experiment(key, sz: dict, keep_populations: bool = False) -> dict:
    """Train, track the test sequence with the three trackers; everything fig5_5 and fig5_6
    report."""
    k_train, k_test, k_fp, k_mk = jax.random.split(key, 4)
    tr = H.train(k_train, sz["n_train"])
    hpdm = tr["hpdm"]
    markov = track.MarkovDynamics.fit(hpdm, tr["b_sequences"], pose_sd=POSE_SD)
    fp = track.FokkerPlanck.untrained(hpdm, pose_sd=POSE_SD)
    te = H.test_sequence(k_test, sz["n_test"])
    s_true = H.true_states(hpdm, te["silhouettes"])
    s0 = s_true[0]
    frames = jnp.asarray(te["frames"])
    out = {"train": tr, "test": te, "s_true": s_true, "markov": markov, "trackers": {}}

    t0 = time.perf_counter()
    asm = fit.asm_track(hpdm, frames, track.pose_of(jnp.asarray(s0)), jnp.asarray(s0[4:]),
                        closed=False)
    jax.block_until_ready(asm.shape)
    out["trackers"]["ASM"] = {"shapes": np.asarray(asm.shape),
                              "fitness": np.asarray(asm.fitness),
                              "seconds": time.perf_counter() - t0}
    init = H.initial_population(hpdm, s0, sz["n_particles"])
    for name, dyn, k in (("Fokker-Planck", fp, k_fp), ("Markov", markov, k_mk)):
        trk = condensation(hpdm, dyn, sz["n_particles"])
        t0 = time.perf_counter()
        res = trk.run(k, frames, init, keep_populations=keep_populations)
        jax.block_until_ready(res.modal_shape)
        out["trackers"][name] = {"shapes": np.asarray(res.modal_shape),
                                 "fitness": np.asarray(res.modal_fitness),
                                 "ess": np.asarray(res.ess),
                                 "result": res, "seconds": time.perf_counter() - t0}
    for r in out["trackers"].values():
        r["errors"] = H.errors(r["shapes"], te["seq"])
    oracle = track.shapes_of(hpdm, jnp.asarray(np.nan_to_num(s_true)))
    out["oracle_errors"] = H.errors(oracle, te["seq"])
    return out


def plot(path, ex):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    for name, r in ex["trackers"].items():
        axes[0].plot(r["fitness"], label=name, lw=1)
        axes[1].plot(r["errors"], label=name, lw=1)
    axes[1].plot(ex["oracle_errors"], color="0.6", lw=0.8, ls=":", label="model floor")
    axes[1].axhline(THRESHOLD_PX, color="k", ls="--", lw=0.8, label="threshold")
    for ax in axes:
        for c in ex["test"]["changes"]:
            ax.axvline(c, color="0.85", lw=0.8, zorder=0)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("modal fitness")
    axes[1].set_ylabel("contour error (px)")
    axes[1].set_ylim(0, min(30, np.nanmax([np.nanmax(r["errors"])
                                           for r in ex["trackers"].values()]) + 1))
    axes[1].set_xlabel("frame (grey lines: sudden changes)")
    axes[0].legend(fontsize=8, ncol=3)
    axes[0].set_title("Fig 5.5: tracking an unseen sequence with sudden shape changes",
                      fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main():
    args = _common.parser(__doc__.splitlines()[0]).parse_args()
    sz = sizes(args.quick)
    t0 = time.perf_counter()
    ex = experiment(jax.random.key(args.seed), sz)
    changes = ex["test"]["changes"]
    rows, results = [], {}
    for name, r in ex["trackers"].items():
        s = H.summary(r["errors"], r["fitness"], changes, THRESHOLD_PX)
        s["seconds"] = r["seconds"]
        results[name] = s
        rows.append([name, f"{s['tracked_fraction']:.2f}", f"{s['median_error_px']:.2f}",
                     f"{s['mean_fitness']:.3f}", f"{s['recovered_fraction']}",
                     f"{s['median_recovery_frames']}"])
    floor = float(np.nanmedian(ex["oracle_errors"]))
    print(f"training: {ex['train']['n_shapes']} shapes, HPDM t = {ex['train']['hpdm'].n_params},"
          f" k = {ex['train']['hpdm'].k}; test: {sz['n_test']} frames, changes at "
          f"{changes.tolist()}; {sz['n_particles']} particles")
    print(_common.table(rows, ["tracker", f"frames <= {THRESHOLD_PX} px", "median err px",
                               "mean fitness", "changes recovered", "median frames to recover"]))
    print(f"model floor (true silhouette fitted by the model): median {floor:.2f} px")
    payload = {"sizes": sz, "threshold_px": THRESHOLD_PX, "pose_sd": POSE_SD,
               "likelihood": LIKELIHOOD, "changes": changes.tolist(), "results": results,
               "model_floor_median_px": floor,
               "per_frame": {n: {"fitness": r["fitness"].tolist(),
                                 "error_px": [None if not np.isfinite(e) else float(e)
                                              for e in r["errors"]]}
                             for n, r in ex["trackers"].items()},
               "seconds_total": time.perf_counter() - t0, "machine": _common.machine()}
    _common.write_json(args.json, payload)
    if args.plot:
        plot(args.plot, ex)


if __name__ == "__main__":
    main()
