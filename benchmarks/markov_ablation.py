"""What moves Markov CONDENSATION against Fokker-Planck after sudden changes (Heap 1998,
§5.3-5.4, §5.6): one setting changed at a time from the fig5_5 set-up.

Per key, the fig5_5 training and unseen test sequence (a sudden change about every 30
frames); each variant tracks every key's test sequence from the first frame's truth and is
scored as fig5_5 scores it (frames to recover from each completed change, censored at the
gap; the mean error in the 15 frames after it; the fraction of frames tracked within
`max(3 px, floor + 1 px)`). Variants: the pose noise, the Fokker-Planck shape noise, the
Markov patch spread, where a jumping particle lands (the destination's centre, the thesis,
or its nearest point to the old shape), a prior count on unseen transitions, soft
membership, the learned per-patch drift, Baum-Welch refinement of the matrix, the
likelihood (the thesis's `f_j / Σ f` against the sharper exponential, and its temperature),
the number of particles, the number of patches, and the learned pose at a jump
(`MarkovDynamics.fit(jump_pose=True)`: a shape's pose jumps with it; fig5_5 measures by
how much). Intervals: 95% bootstrap over changes.

It reports and does not judge: the thesis makes no claim about these settings (fig5_5 and
fig5_6 hold its claims), so there is no `outcome:` line. The JSON has every variant's
per-change numbers.

Usage: python benchmarks/markov_ablation.py [--quick] [--keys N] [--json PATH] [--seed S]
"""

from __future__ import annotations

import dataclasses
import time

import _claims
import _common
import _hand_tracking as H
import fig5_5
import jax
import numpy as np

from jaxshape import pipeline, track

POSE_SD = fig5_5.POSE_SD


def sizes(quick: bool) -> dict:
    if quick:
        return {"n_train": 300, "n_test": 60, "n_particles": 100, "n_keys": 1}
    return {"n_train": 1200, "n_test": 300, "n_particles": 300, "n_keys": 4}


def _fp(sd=0.3, pose=1.0):
    def make(setup):
        return track.FokkerPlanck.untrained(setup["hpdm"], pose_sd=tuple(
            pose * p for p in POSE_SD), shape_sd=sd)
    return make


def _markov(pose=1.0, refine=False, **kw):
    def make(setup):
        seqs = setup["s_sequences" if kw.get("jump_pose") else "b_sequences"]
        dyn = track.MarkovDynamics.fit(setup["hpdm"], seqs, pose_sd=tuple(
            pose * p for p in POSE_SD), **kw)
        return dyn.refine(setup["b_sequences"], n_iter=5) if refine else dyn
    return make


# name -> (dynamics maker, tracker settings: CondensationOptions fields or n_particles,
# patches k)
VARIANTS = {
    "Fokker-Planck shape_sd 0.3 (the default)": (_fp(), {}, None),
    "Markov spread 1.0 (the thesis)": (_markov(), {}, None),
    "Fokker-Planck shape_sd 0.15": (_fp(0.15), {}, None),
    "Fokker-Planck shape_sd 0.6": (_fp(0.6), {}, None),
    "Fokker-Planck shape_sd 1.0": (_fp(1.0), {}, None),
    "Fokker-Planck shape_sd 2.0": (_fp(2.0), {}, None),
    "Markov spread 3.0": (_markov(spread=3.0), {}, None),
    "Fokker-Planck pose noise x0.5": (_fp(pose=0.5), {}, None),
    "Markov pose noise x0.5": (_markov(pose=0.5), {}, None),
    "Fokker-Planck pose noise x2": (_fp(pose=2.0), {}, None),
    "Markov pose noise x2": (_markov(pose=2.0), {}, None),
    "Markov spread 0.5": (_markov(spread=0.5), {}, None),
    "Markov spread 1.5": (_markov(spread=1.5), {}, None),
    "Markov landing at the nearest point": (_markov(landing="nearest"), {}, None),
    "Markov prior count 0.1": (_markov(pseudo_count=0.1), {}, None),
    "Markov + jump pose": (_markov(jump_pose=True), {}, None),
    "Markov + jump pose, spread 1.5": (_markov(jump_pose=True, spread=1.5), {}, None),
    "Markov + jump pose, prior count 0.1": (_markov(jump_pose=True, pseudo_count=0.1), {},
                                            None),
    "Markov soft membership": (_markov(soft=True, membership="soft"), {}, None),
    "Markov learned drift": (_markov(drift=True), {}, None),
    "Markov Baum-Welch": (_markov(refine=True), {}, None),
    "Fokker-Planck likelihood f/sum f": (_fp(), {"likelihood": "fitness"}, None),
    "Markov likelihood f/sum f": (_markov(), {"likelihood": "fitness"}, None),
    "Fokker-Planck temperature 0.1": (_fp(), {"temperature": 0.1}, None),
    "Markov temperature 0.1": (_markov(), {"temperature": 0.1}, None),
    "Fokker-Planck 1000 particles": (_fp(), {"n_particles": 1000}, None),
    "Markov 1000 particles": (_markov(), {"n_particles": 1000}, None),
    "Fokker-Planck 100 particles": (_fp(), {"n_particles": 100}, None),
    "Markov 100 particles": (_markov(), {"n_particles": 100}, None),
    "Markov 10 patches": (_markov(), {}, 10),
    "Markov 40 patches": (_markov(), {}, 40),
}


def setups(key, sz: dict, n_keys: int, ks) -> list[dict]:
    """Per key: the training (an HPDM for each patch count wanted) and the test sequence."""
    out = []
    for i in range(n_keys):
        k_train, k_test, _ = jax.random.split(jax.random.fold_in(key, 1000 + i), 3)
        tr = H.train(k_train, sz["n_train"])
        models = {None: tr["hpdm"]}
        for k in ks:
            hpdm = pipeline.fit_hpdm(jax.random.fold_in(k_train, k), tr["shapes"], k)
            models[k] = hpdm
        runs = {k: pipeline.parameter_runs(m, tr["shapes"], tr["frame_index"], min_length=4)
                for k, m in models.items()}
        state_runs = {k: pipeline.state_runs(m, tr["shapes"], tr["frame_index"], min_length=4)
                      for k, m in models.items()}
        tests = {k: fig5_5.sequence(k_test, m, sz["n_test"]) for k, m in models.items()}
        out.append({"models": models, "runs": runs, "state_runs": state_runs, "tests": tests,
                    "key": jax.random.fold_in(key, 5000 + i)})
    return out


def run_variant(name: str, spec, sets: list[dict], sz: dict) -> dict:
    make, options, k = spec
    options = dict(options)
    n = options.pop("n_particles", sz["n_particles"])
    rec, after, tracked = [], [], []
    for s in sets:
        setup = {"hpdm": s["models"][k], "b_sequences": s["runs"][k],
                 "s_sequences": s["state_runs"][k]}
        te = s["tests"][k]
        trk = fig5_5.condensation(setup["hpdm"], make(setup), n,
                                  dataclasses.replace(fig5_5.OPTIONS, **options))
        r = fig5_5.score(fig5_5.run_stochastic(trk, s["key"], te), te)
        rec += r["recovery_frames"]
        after += r["error_after_px"]
        tracked.append(r["tracked_fraction"])
    return {"recovery_frames": rec, "error_after_px": after, "tracked_fraction": tracked}


def main():
    p = _common.parser(__doc__.splitlines()[0])
    p.add_argument("--keys", type=int)
    args = p.parse_args()
    sz = sizes(args.quick)
    n_keys = args.keys or sz["n_keys"]
    t0 = time.perf_counter()
    ks = sorted({v[2] for v in VARIANTS.values() if v[2] is not None})
    sets = setups(jax.random.key(args.seed), sz, n_keys, ks)
    results, rows = {}, []
    for name, spec in VARIANTS.items():
        r = run_variant(name, spec, sets, sz)
        results[name] = r
        f = _claims.mean_interval(r["recovery_frames"])
        e = _claims.mean_interval(r["error_after_px"])
        rows.append([name, f"{f[0]:.1f} [{f[1]:.1f}, {f[2]:.1f}]",
                     f"{e[0]:.2f} [{e[1]:.2f}, {e[2]:.2f}]",
                     f"{np.mean(r['tracked_fraction']):.2f}"])
        print(" | ".join(rows[-1]), flush=True)
    n_changes = len(results["Markov spread 1.0 (the thesis)"]["recovery_frames"])
    print(f"{n_keys} keys, {n_changes} sudden changes; {sz['n_particles']} particles unless "
          f"named; intervals 95% over changes")
    print(_common.table(rows, ["variant", "frames to recover", "error 15 frames after px",
                               "frames tracked"]))
    _common.write_json(args.json, {"experiment": "markov_ablation", "quick": args.quick,
                                   "sizes": sz, "n_keys": n_keys, "results": results,
                                   "seconds_total": time.perf_counter() - t0})


if __name__ == "__main__":
    main()
