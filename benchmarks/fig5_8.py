"""Fig 5.8 (Heap 1998, §5.5, Figs 5.7-5.8): the hybrid tracker (50 particles, 50 ASM cycles
shared per frame in proportion to fitness) against CONDENSATION with 150 particles and ASM
with re-initialisation, on typical hand movement at moderate speed and at 8x speed (every
eighth frame).

Set-up (`_hand_tracking`): the fig5_5 HPDM and Markov dynamics, trained on one rendered
sequence; the test is a continuous gesture walk from another key (`kind="typical"`), the 8x
version being frames 0, 8, 16, ... of the same script. Both stochastic trackers use the
Markov dynamics and the same likelihood; every tracker starts from the first frame's truth.
ASM re-initialisation (the thesis's "very slow failure recovery mechanism ... for the purpose
of illustration only"): when a frame's fitness falls below `FITNESS_FAIL`, 2,000 random
states around the last pose (shape parameters drawn from the training shapes) are scored and
ASM is run from the best 8; the best result is kept and counted as a re-initialisation.

Where the hybrid's time goes: one frame's pieces timed alone (preparing the frame, i.e.
smoothing, edge strengths and packing, which every tracker does once whatever its particles,
without and with the grey levels the ASM reads; the fitness of 50 and 150 particles; the
refinement with at most 4 and 8 iterations a particle), and its time per frame at budgets
of 25, 50 and 100 ASM iterations (whole warm runs taking turns), which follows the budget.

Reported per tracker and speed: failures (frames whose contour error is above
`max(3 px, floor + 1 px)`, the floor being the model's own fit of the true silhouette, as in
fig5_5; and how many separate failure episodes), the median error, re-initialisations
(ASM), and the time per frame (a second, warm run of the whole sequence); the hybrid's time
over CONDENSATION's. The thesis: the hybrid
beats CONDENSATION and runs ~1.5x faster; at 8x speed ASM needs re-initialising every few
frames while the hybrid fails at most once and recovers by itself.

Usage: python benchmarks/fig5_8.py [--quick] [--json PATH] [--plot PATH] [--seed S]
"""

from __future__ import annotations

import time

import _claims
import _common
import _hand_tracking as H
import fig5_5
import jax
import jax.numpy as jnp
import numpy as np

from jaxshape import fit, track

THRESHOLD_PX = fig5_5.THRESHOLD_PX
FITNESS_FAIL = 0.6
N_RECOVERY = 2000
N_RECOVERY_STARTS = 8


def sizes(quick: bool) -> dict:
    if quick:
        return {"n_train": 300, "n_moderate": 40, "n_fast": 12, "hybrid": (24, 24),
                "condensation": 48}
    return {"n_train": 1200, "n_moderate": 400, "n_fast": 60, "hybrid": (50, 50),
            "condensation": 150}


def episodes(bad: np.ndarray) -> int:
    return int(np.sum(bad & ~np.concatenate([[False], bad[:-1]])))


class ASMWithRecovery:
    """ASM frame to frame, re-initialised by a slow global search when fitness drops."""

    def __init__(self, hpdm, b_train, key):
        self.hpdm = hpdm
        self.b_train = jnp.asarray(b_train, jnp.float32)
        self.key = key
        measure, opts = fig5_5.MEASURE, fit.ASMOptions()
        self.measure, self.opts = measure, opts
        self.search = jax.jit(jax.vmap(
            lambda s, img: _search(hpdm, measure, img, s, opts), in_axes=(0, None)))
        self.one = jax.jit(lambda s, img: _search(hpdm, measure, img, s, opts))
        self.score = jax.jit(lambda s, img: measure.fitness(img, track.shapes_of(hpdm, s)))

    def run(self, frames, s0):
        s = jnp.asarray(s0, jnp.float32)
        shapes, fitness, reinit = [], [], []
        key = self.key
        for frame in frames:
            img = self.measure.prepare(frame)
            s, f = self.one(s, img)
            re = False
            if float(f) < FITNESS_FAIL:
                key, sub = jax.random.split(key)
                s, f = self.recover(sub, s, img)
                re = True
            shapes.append(np.asarray(track.shapes_of(self.hpdm, s[None])[0]))
            fitness.append(float(f))
            reinit.append(re)
        return np.stack(shapes), np.array(fitness), np.array(reinit)

    def recover(self, key, s, img):
        k1, k2, k3 = jax.random.split(key, 3)
        n = N_RECOVERY
        idx = jax.random.randint(k1, (n,), 0, self.b_train.shape[0])
        pose = s[:4] + jnp.array([40.0, 40.0, 0.1, 0.3]) * jax.random.uniform(
            k2, (n, 4), minval=-1.0, maxval=1.0)
        cand = jnp.concatenate([pose, self.b_train[idx]], axis=1)
        f = self.score(cand, img)
        best = cand[jnp.argsort(-f)[:N_RECOVERY_STARTS]]
        s_new, f_new = self.search(best, img)
        i = int(jnp.argmax(f_new))
        return s_new[i], f_new[i]


def _search(hpdm, measure, img, s, opts):
    r = fit.asm_search(hpdm, measure, img, track.pose_of(s), s[track.POSE_DIM:], opts)
    return track.state_vector(r.pose, r.b), r.fitness


def run_stochastic(trk, key, frames, init):
    res = trk.run(key, frames, init)  # compile + run
    jax.block_until_ready(res.modal_shape)
    t0 = time.perf_counter()
    res = trk.run(key, frames, init)
    jax.block_until_ready(res.modal_shape)
    return res, (time.perf_counter() - t0) / frames.shape[0]


def experiment(key, sz):
    k_train, k_test, k_h, k_c, k_a = jax.random.split(key, 5)
    tr = H.train(k_train, sz["n_train"])
    hpdm = tr["hpdm"]
    markov = track.MarkovDynamics.fit(hpdm, tr["b_sequences"], pose_sd=fig5_5.POSE_SD)
    n_h, budget = sz["hybrid"]
    hybrid = fig5_5.hybrid(hpdm, markov, n_h, budget)
    cond = fig5_5.condensation(hpdm, markov, sz["condensation"])
    # the control for the hybrid's cost: its CONDENSATION alone, without the refinement
    bare = fig5_5.condensation(hpdm, markov, n_h)
    out = {"train": tr, "speeds": {}}
    for speed, n, step in (("moderate", sz["n_moderate"], 1), ("8x", sz["n_fast"], 8)):
        te = H.test_sequence(k_test, n, kind="typical", step=step)
        s_true = H.true_states(hpdm, te["silhouettes"])
        floor = H.floor_errors(hpdm, s_true, te["seq"])
        frames = jnp.asarray(te["frames"])
        if speed == "moderate":
            moderate = frames, s_true
        res = {}
        r, spf = run_stochastic(hybrid, k_h, frames, H.initial_population(hpdm, s_true[0], n_h))
        res["hybrid"] = {"shapes": np.asarray(r.modal_shape),
                         "fitness": np.asarray(r.modal_fitness), "s_per_frame": spf}
        r, spf = run_stochastic(cond, k_c, frames,
                                H.initial_population(hpdm, s_true[0], sz["condensation"]))
        res["CONDENSATION"] = {"shapes": np.asarray(r.modal_shape),
                               "fitness": np.asarray(r.modal_fitness), "s_per_frame": spf}
        r, spf = run_stochastic(bare, k_h, frames, H.initial_population(hpdm, s_true[0], n_h))
        res[f"CONDENSATION {n_h}, no refinement"] = {
            "shapes": np.asarray(r.modal_shape), "fitness": np.asarray(r.modal_fitness),
            "s_per_frame": spf}
        asm = ASMWithRecovery(hpdm, tr["b"], k_a)
        asm.run(te["frames"][:2], s_true[0])  # compile
        t0 = time.perf_counter()
        shapes, fitness, reinit = asm.run(te["frames"], s_true[0])
        res["ASM + re-init"] = {"shapes": shapes, "fitness": fitness, "reinit": reinit,
                                "s_per_frame": (time.perf_counter() - t0) / n}
        for v in res.values():
            v["errors"] = H.errors(v["shapes"], te["seq"])
        out["speeds"][speed] = {"results": res, "n_frames": n, "step": step, "floor": floor}
    out["costs"] = costs(hpdm, markov, *moderate, sz, k_h)
    return out


BUDGETS = (25, 50, 100)
CAPS = (4, 8)


def _ms(fn, *args) -> float:
    return 1e3 * _common.time_call(fn, *args, repeats=15, inner=5)["median_s"]


def costs(hpdm, markov, frames, s_true, sz, key) -> dict:
    """Where the hybrid's time goes, piece by piece on one frame, and its time per frame
    against its budget (whole warm runs of the moderate sequence): a cost that follows the
    budget grows in proportion to it, whatever the shares."""
    n_h, budget = sz["hybrid"]
    hyb = fig5_5.hybrid(hpdm, markov, n_h, budget)
    cond = fig5_5.condensation(hpdm, markov, sz["condensation"])
    frame = frames[len(frames) // 2]
    img = hyb._prepare(frame)
    s0 = jnp.asarray(s_true[len(frames) // 2])
    spread = jnp.concatenate([jnp.asarray(fig5_5.POSE_SD, jnp.float32),
                              0.3 * jnp.asarray(hpdm.param_sd, jnp.float32)])
    s = s0 + spread * jax.random.normal(key, (max(n_h, sz["condensation"]), s0.shape[0]))
    pop = H.initial_population(hpdm, s0, n_h)
    pop = track.Particles(s[:n_h], pop.s_prev, pop.patch)
    fitness = jax.jit(lambda img, s: hyb._fitness(img, s)[0])
    f = fitness(img, pop.s)
    out = {"prepare_edges_ms": _ms(jax.jit(lambda x: cond._prepare(x)), frame),
           "prepare_edges_grey_ms": _ms(jax.jit(lambda x: hyb._prepare(x)), frame),
           f"fitness_{n_h}_ms": _ms(fitness, img, s[:n_h]),
           f"fitness_{sz['condensation']}_ms": _ms(fitness, img, s[:sz["condensation"]])}
    for cap in CAPS:
        ref = track.ASMRefiner(budget, cap, hyb.refiner.options)
        out[f"refinement_cap{cap}_ms"] = _ms(jax.jit(
            lambda p, f, img, ref=ref: ref(None, hpdm, hyb.measure, p, f, img)), pop, f, img)
    init = H.initial_population(hpdm, s_true[0], n_h)
    trackers = {b: fig5_5.hybrid(hpdm, markov, n_h, b) for b in BUDGETS}
    for trk in trackers.values():  # compile
        jax.block_until_ready(trk.run(key, frames, init).modal_shape)
    samples = {b: [] for b in BUDGETS}
    for _ in range(fig5_5.TIMING_ROUNDS):  # taking turns, so the machine's drift falls alike
        for b, trk in trackers.items():
            t0 = time.perf_counter()
            jax.block_until_ready(trk.run(key, frames, init).modal_shape)
            samples[b].append(1e3 * (time.perf_counter() - t0) / frames.shape[0])
    out["ms_per_frame_by_budget"] = {str(b): float(np.median(v)) for b, v in samples.items()}
    return out




def claims(res: dict, quick: bool) -> list[dict]:
    """The thesis's Fig 5.8 claims from the per-speed numbers `res[speed][tracker]`."""
    mod, fast = res["moderate"], res["8x"]
    ratio = mod["hybrid"]["ms_per_frame"] / mod["CONDENSATION"]["ms_per_frame"]
    bare = [v for k, v in mod.items() if k.endswith("no refinement")]
    bound = (f"; its CONDENSATION alone, without the refinement, "
             f"{bare[0]['ms_per_frame'] / mod['CONDENSATION']['ms_per_frame']:.2f}x" if bare
             else "")
    fewer = mod["hybrid"]["failed_frames"] < mod["CONDENSATION"]["failed_frames"]
    reinit_every = fast["ASM + re-init"]["n_frames"] / max(
        1, fast["ASM + re-init"]["reinitialisations"])
    h8 = fast["hybrid"]["failure_episodes"]
    return [
        _claims.claim("the hybrid (50 particles, 50 ASM cycles) fails on fewer frames than "
                      "CONDENSATION with 150 particles", "hybrid beats CONDENSATION",
                      mod["hybrid"]["failed_frames"], held=fewer, tested=not quick,
                      note=f"failed frames at moderate speed, CONDENSATION "
                           f"{mod['CONDENSATION']['failed_frames']}"),
        _claims.claim("the hybrid runs faster than CONDENSATION with 150 particles",
                      "~1.5x faster (<= 0.67x the time)", ratio, held=ratio <= 0.67,
                      tested=not quick,
                      note=f"time per frame, hybrid / CONDENSATION, one run{bound}"),
        _claims.claim("at 8x speed ASM needs re-initialising every few frames",
                      "every few frames", reinit_every, held=reinit_every <= 10,
                      tested=not quick, note="frames per re-initialisation (held at <= 10)"),
        _claims.claim("at 8x speed the hybrid fails at most once and recovers by itself",
                      "at most 1 failure episode", h8, held=h8 <= 1, tested=not quick,
                      note=f"failure episodes; CONDENSATION "
                           f"{fast['CONDENSATION']['failure_episodes']}, ASM + re-init "
                           f"{fast['ASM + re-init']['failure_episodes']}"),
    ]


def plot(path, ex):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 3.8))
    for ax, (speed, sp) in zip(axes, ex["speeds"].items()):
        for name, r in sp["results"].items():
            ax.plot(r["errors"], label=name, lw=1)
            if "reinit" in r:
                ax.plot(np.flatnonzero(r["reinit"]), r["errors"][r["reinit"]], "kx", ms=4,
                        label="ASM re-initialised")
        ax.axhline(THRESHOLD_PX, color="k", ls="--", lw=0.8, label="threshold")
        ax.set_title(f"{speed} speed", fontsize=9)
        ax.set_xlabel("frame")
        ax.set_ylabel("contour error (px)")
        ax.set_ylim(0, 20)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle("Fig 5.8: hybrid against CONDENSATION and ASM", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main():
    args = _common.parser(__doc__.splitlines()[0]).parse_args()
    sz = sizes(args.quick)
    t0 = time.perf_counter()
    ex = experiment(jax.random.key(args.seed), sz)
    rows, payload = [], {"experiment": "fig5_8", "quick": args.quick, "sizes": sz,
                         "threshold_px": THRESHOLD_PX, "fitness_fail": FITNESS_FAIL,
                         "speeds": {}}
    for speed, sp in ex["speeds"].items():
        res = {}
        for name, r in sp["results"].items():
            limit = fig5_5.thresholds(sp["floor"])
            bad = ~(np.isfinite(r["errors"]) & (r["errors"] <= limit))
            res[name] = {"n_frames": sp["n_frames"], "failed_frames": int(bad.sum()),
                         "failure_episodes": episodes(bad),
                         "median_error_px": float(np.nanmedian(r["errors"])),
                         "reinitialisations": int(np.sum(r.get("reinit", [0]))),
                         "ms_per_frame": 1e3 * r["s_per_frame"],
                         "error_px": [float(e) for e in r["errors"]]}
            rows.append([speed, name, f"{bad.sum()}/{sp['n_frames']}", episodes(bad),
                         f"{res[name]['median_error_px']:.2f}",
                         res[name]["reinitialisations"], f"{1e3 * r['s_per_frame']:.1f}"])
        ratio = res["hybrid"]["ms_per_frame"] / res["CONDENSATION"]["ms_per_frame"]
        payload["speeds"][speed] = {"results": res, "hybrid_over_condensation_time": ratio}
        rows.append([speed, "hybrid / CONDENSATION time", f"{ratio:.2f}", "", "", "", ""])
    print(_common.table(rows, ["speed", "tracker", "failed frames", "failure episodes",
                               "median err px", "re-inits", "ms / frame"]))
    c = ex["costs"]
    (n_h, budget), n_c = sz["hybrid"], sz["condensation"]
    print(f"one frame's pieces, ms (median of warm calls): preparing the edges "
          f"{c['prepare_edges_ms']:.2f} (every tracker does it once), edges and grey levels "
          f"(the hybrid's) "
          f"{c['prepare_edges_grey_ms']:.2f}; the fitness of {n_h} particles "
          f"{c[f'fitness_{n_h}_ms']:.2f}, of {n_c} {c[f'fitness_{n_c}_ms']:.2f}; {budget} ASM "
          f"iterations over {n_h} particles (profiles of every particle, then the rounds) "
          + ", ".join(f"max {cap} a particle {c[f'refinement_cap{cap}_ms']:.2f}"
                      for cap in CAPS))
    print("the hybrid's time per frame against its budget (ASM iterations a frame): "
          + ", ".join(f"{b}: {v:.2f} ms" for b, v in c["ms_per_frame_by_budget"].items()))
    results = {sp: v["results"] for sp, v in payload["speeds"].items()}
    payload["claims"] = _claims.report(claims(results, args.quick))
    payload["costs"] = ex["costs"]
    payload.update({"seconds_total": time.perf_counter() - t0, "machine": _common.machine()})
    _common.write_json(args.json, payload)
    if args.plot:
        plot(args.plot, ex)


if __name__ == "__main__":
    main()
