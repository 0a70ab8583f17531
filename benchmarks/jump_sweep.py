"""Sudden changes of every size (Heap 1998, §5.4, Fig 5.1): untrained Fokker-Planck and
Markov CONDENSATION against the size of a change, from small steps to the thesis's
'wormholes', on unseen sequences.

Set-up: fig5_5's, key for key (the same training sequences, HPDMs, Markov matrices, noise
selection and trackers, 300 particles each), with the test sequence of each key rendered
at several change sizes: `data.hand_test_sequence(jump=α)` makes every sudden change α of
the full discontinuity (fingers closing α of the way, the hand turning α of the way to its
side view, and back), about every 30 frames; α = 1 is fig5_5's own test sequence. Training
only ever shows full changes, so the smaller ones, and the shapes part-way, are unseen.

Per size: the measured jump `|Δb| / |σ_b|` (the true states' shape parameters across the
change, over the norm of the training s.d.), frames to recover and the error in the 15
frames after each completed change (fig5_5's measures and threshold), the fraction of frames
tracked, and the paired difference Markov - Fokker-Planck in frames to recover, with 95%
bootstrap intervals over the changes. A claim per size and Markov variant: Markov recovers
in fewer frames than Fokker-Planck (the interval below 0).

The thesis's argument (§5.1-5.2): a small change stays within Fokker-Planck's noise; a
large one is a jump between distant patches that only a learned transition bridges.

Usage: python benchmarks/jump_sweep.py [--quick] [--keys N] [--json PATH] [--seed S]
"""

from __future__ import annotations

import time

import _claims
import _common
import _hand_tracking as H
import fig5_5
import jax
import numpy as np

from jaxshape import track

TRACKERS = ("Fokker-Planck", "Markov", "Markov + jump pose")


def sizes(quick: bool) -> dict:
    base = fig5_5.sizes(quick)
    jumps = (0.5, 1.0) if quick else (0.25, 0.5, 0.75, 1.0)
    return {**base, "jumps": jumps}


def one_key(key, sz: dict, noise: dict) -> dict:
    """fig5_5's key: train, then track the test sequence at every change size."""
    k_train, k_test, k_run = jax.random.split(key, 3)
    tr = H.train(k_train, sz["n_train"])
    hpdm = tr["hpdm"]
    dyn = {"Fokker-Planck": track.FokkerPlanck.untrained(
        hpdm, pose_sd=fig5_5.POSE_SD, shape_sd=noise["fp_shape_sd"]),
        **{m: fig5_5.markov_dynamics(m, tr, noise["markov_spread"][m]) for m in fig5_5.MARKOVS}}
    out = {}
    for jump in sz["jumps"]:
        te = fig5_5.sequence(k_test, hpdm, sz["n_test"], jump)
        runs = {}
        for name in TRACKERS:
            k = jax.random.fold_in(k_run, fig5_5.TRACKERS.index(name))  # fig5_5's run keys
            trk = fig5_5.condensation(hpdm, dyn[name], sz["n_particles"])
            r = fig5_5.score(fig5_5.run_stochastic(trk, k, te), te)
            runs[name] = {f: r[f] for f in ("recovery_frames", "recovered", "error_after_px",
                                            "tracked_fraction")}
        out[jump] = {"trackers": runs, "jumps": fig5_5.jump_sizes(hpdm, te)}
    return out


def pooled(keys: list[dict], jumps) -> dict:
    out = {}
    for jump in jumps:
        rs = [k[jump] for k in keys]
        out[jump] = {"jumps": sum((r["jumps"] for r in rs), []), "trackers": {
            name: {"recovery_frames": sum((r["trackers"][name]["recovery_frames"] for r in rs),
                                          []),
                   "recovered": sum((r["trackers"][name]["recovered"] for r in rs), []),
                   "error_after_px": sum((r["trackers"][name]["error_after_px"] for r in rs),
                                         []),
                   "tracked_fraction": [r["trackers"][name]["tracked_fraction"] for r in rs]}
            for name in TRACKERS}}
    return out


def claims(pool: dict, n_keys: int, quick: bool) -> list[dict]:
    """Per change size and Markov variant: Markov recovers faster than Fokker-Planck."""
    out = []
    for jump, p in pool.items():
        fp = p["trackers"]["Fokker-Planck"]["recovery_frames"]
        n_changes = len(fp)
        tested = (not quick and n_keys >= fig5_5.MIN_KEYS
                  and n_changes >= fig5_5.MIN_CHANGES)
        size = float(np.nanmean(p["jumps"]))
        for name in fig5_5.MARKOVS:
            label = f"{name} (eq 5.4)" if name == "Markov" else name
            out.append(fig5_5.recovery_claim(
                f"{label} recovers in fewer frames than untrained Fokker-Planck from changes "
                f"of {jump:g} of the full discontinuity",
                p["trackers"][name]["recovery_frames"], fp, tested,
                f"mean jump |Δb|/|σ_b| {size:.2f}; {n_keys} keys, {n_changes} changes"))
    return out


def rows(pool: dict) -> list[list]:
    out = []
    for jump, p in pool.items():
        size = _claims.mean_interval(p["jumps"])
        fp = p["trackers"]["Fokker-Planck"]
        for name in TRACKERS:
            r = p["trackers"][name]
            rf = _claims.mean_interval(r["recovery_frames"])
            ea = _claims.mean_interval(r["error_after_px"])
            tf = _claims.mean_interval(r["tracked_fraction"])
            d = ("" if name == "Fokker-Planck" else "{:+.1f} [{:+.1f}, {:+.1f}]".format(
                *_claims.paired_interval(r["recovery_frames"], fp["recovery_frames"])))
            out.append([f"{jump:g}", f"{size[0]:.2f}", name, len(r["recovery_frames"]),
                        f"{np.mean(r['recovered']):.2f}",
                        f"{rf[0]:.1f} [{rf[1]:.1f}, {rf[2]:.1f}]", d,
                        f"{ea[0]:.2f} [{ea[1]:.2f}, {ea[2]:.2f}]",
                        f"{tf[0]:.2f} [{tf[1]:.2f}, {tf[2]:.2f}]"])
    return out


def main():
    args, sz, n_keys = fig5_5.keyed_args(__doc__, sizes)
    t0 = time.perf_counter()
    key = jax.random.key(args.seed)
    noise = fig5_5.select_noise(key, sz)  # fig5_5's rule and validation sequence
    keys = [one_key(jax.random.fold_in(key, 1000 + i), sz, noise) for i in range(n_keys)]
    pool = pooled(keys, sz["jumps"])
    print(f"noise (fig5_5's selection): Fokker-Planck shape_sd {noise['fp_shape_sd']}, "
          f"Markov spread {noise['markov_spread']}; {n_keys} keys x {sz['n_test']} frames, "
          f"{sz['n_particles']} particles")
    print(_common.table(rows(pool), [
        "change size α", "jump |Δb|/|σ_b|", "tracker", "changes", "recovered",
        "frames to recover", "Markov - FP", f"error {fig5_5.AFTER} frames after px",
        "frames tracked"]))
    cl = _claims.report(claims(pool, n_keys, args.quick))
    payload = {"experiment": "jump_sweep", "quick": args.quick, "sizes": sz, "n_keys": n_keys,
               "noise": {k: v for k, v in noise.items() if k != "sweep"}, "claims": cl,
               "results": {str(j): v for j, v in pool.items()},
               "seconds_total": time.perf_counter() - t0}
    _common.write_json(args.json, payload)


if __name__ == "__main__":
    main()
