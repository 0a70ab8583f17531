"""Fig 5.5 (Heap 1998, §5.4, Figs 5.3-5.5): ASM, untrained Fokker-Planck CONDENSATION and
Markov CONDENSATION, plain and hybrid (§5.5), on unseen hand sequences with a sudden shape
change about every 30 frames, over many keys.

Set-up (`_hand_tracking`), per key: an HPDM of 20 patches and the Markov transition matrix
learned from a continuous rendered training sequence of smooth and sudden gesture changes
through the automatic pipeline (100 landmarks); the test sequence comes from another key
and is never seen in training. Every tracker starts from the first frame's true state.
ASM: `fit.asm_track` (each frame from the last). CONDENSATION: `track.Condensation` with
the untrained Fokker-Planck dynamics (zero velocity, a Gaussian spread) or the Markov
dynamics of eq 5.4, the same particle count, likelihood, pose noise and HPDM constraint.
§5.4 ran Fig 5.5 with the hybrid CONDENSATION; both hybrids (`track.hybrid_tracker`, a
budget of ASM iterations a frame shared by fitness) are run beside the plain trackers.

A fair opponent: each stochastic tracker's shape noise is chosen by the same rule, the
best of a small sweep (Fokker-Planck `shape_sd`, Markov `spread`) on a validation sequence
made from the first training key (never a test sequence).

Measured (ground truth the thesis did not have): a frame is tracked when its contour error
is within `max(3 px, floor + 1 px)`, the floor being the model's own best fit of the true
silhouette (about 30% of these frames are over 3 px even for that fit, so a fixed 3 px
would measure the model, not the tracker). Per sudden change, counted from the frame the
true shape has finished changing: frames to recover (tracked for 3 frames running; a
change never recovered before the next counts as the whole gap), and the mean error in
the 15 frames after it. Between changes: the median error from 15 frames after a change to
the next. Intervals: 95% bootstrap over changes (paired differences) or keys.

The thesis: ASM cannot follow the changes, untrained Fokker-Planck partly recovers, Markov
CONDENSATION quickly returns to full fitness.

Usage: python benchmarks/fig5_5.py [--quick] [--keys N] [--json PATH] [--plot PATH] [--seed S]
"""

from __future__ import annotations

import time

import _claims
import _common
import _hand_tracking as H
import jax
import jax.numpy as jnp
import numpy as np

from jaxshape import data, fit, pipeline, track

THRESHOLD_PX = 3.0
FLOOR_MARGIN_PX = 1.0
HOLD = 3
AFTER = 15
POSE_SD = pipeline.POSE_SD
MEASURE = pipeline.MEASURE  # the hand's outline, open at the wrist
OPTIONS = pipeline.OPTIONS  # a sharp exponential likelihood on the contour fitness
LIKELIHOOD = {"likelihood": OPTIONS.likelihood, "temperature": OPTIONS.temperature}
FP_SWEEP = (0.3, 0.6, 1.0, 1.5, 2.0)  # untrained Fokker-Planck shape_sd (x the shape s.d.)
MARKOV_SWEEP = (0.5, 1.0, 1.5, 2.0, 3.0)  # Markov spread (x each patch's s.d.)
TRACKERS = ("ASM", "Fokker-Planck", "Markov", "Markov + jump pose", "hybrid Fokker-Planck",
            "hybrid Markov", "hybrid Markov + jump pose")
MARKOVS = ("Markov", "Markov + jump pose")
MIN_KEYS, MIN_CHANGES = 10, 20  # what the claims need to be tested


def sizes(quick: bool) -> dict:
    if quick:
        return {"n_train": 300, "n_test": 60, "n_particles": 100, "n_keys": 1,
                "hybrid": (50, 50), "sweep": False}
    return {"n_train": 1200, "n_test": 300, "n_particles": 300, "n_keys": 10,
            "hybrid": (100, 100), "sweep": True}


def condensation(model, dynamics, n: int, options=OPTIONS) -> track.Condensation:
    return track.Condensation(model, dynamics, n_particles=n, measure=MEASURE, options=options)


def hybrid(model, dynamics, n: int, budget: int) -> track.Condensation:
    return track.hybrid_tracker(model, dynamics, n, budget=budget, measure=MEASURE,
                                options=OPTIONS)


def sequence(key, hpdm, n_frames: int, jump: float = 1.0) -> dict:
    te = H.test_sequence(key, n_frames, jump=jump)
    s_true = H.true_states(hpdm, te["silhouettes"])
    te["s_true"] = s_true
    te["floor"] = H.floor_errors(hpdm, s_true, te["seq"])
    te["done"] = np.asarray(te["changes"]) + data.SUDDEN_FRAMES  # the change has completed
    return te


def thresholds(floor: np.ndarray) -> np.ndarray:
    return np.maximum(THRESHOLD_PX, np.nan_to_num(floor, nan=np.inf) + FLOOR_MARGIN_PX)


def per_change(errors: np.ndarray, te: dict, fitness=None) -> dict:
    """Frames to recover (censored at the gap), the mean error and modal fitness in the
    `AFTER` frames after each completed change, and the median error between changes."""
    e = np.asarray(errors, np.float64)
    fit = np.full(e.shape, np.nan) if fitness is None else np.asarray(fitness, np.float64)
    good = np.where(np.isfinite(e), e <= thresholds(te["floor"]), False)
    done = [int(c) for c in te["done"] if c < len(e)]
    rec, recovered, after, fit_after, between = [], [], [], [], []
    for i, c in enumerate(done):
        stop = done[i + 1] if i + 1 < len(done) else len(e)
        r = next((f - c for f in range(c, stop - HOLD + 1) if good[f:f + HOLD].all()), None)
        rec.append(float(stop - c if r is None else r))
        recovered.append(r is not None)
        after.append(float(np.nanmean(e[c:min(stop, c + AFTER)])))
        fit_after.append(float(np.mean(fit[c:min(stop, c + AFTER)])))
        if stop - (c + AFTER) >= 3:
            between.append(float(np.nanmedian(e[c + AFTER:stop])))
    return {"recovery_frames": rec, "recovered": recovered, "error_after_px": after,
            "fitness_after": fit_after, "error_between_px": between,
            "tracked_fraction": float(np.mean(good))}


TIMING_ROUNDS = 5


def run_stochastic(trk, key, te, keep_populations=False) -> dict:
    """One tracked sequence (`timings` measures the time per frame)."""
    init = H.initial_population(trk.model, te["s_true"][0], trk.n_particles)
    res = trk.run(key, jnp.asarray(te["frames"]), init, keep_populations=keep_populations)
    jax.block_until_ready(res.modal_shape)
    return {"shapes": np.asarray(res.modal_shape), "fitness": np.asarray(res.modal_fitness),
            "ms_per_frame": np.nan, "result": res, "tracker": trk, "key": key}


def timings(runs: dict, te) -> dict:
    """The median time per frame (ms) of warm runs of the whole sequence, the trackers
    taking turns for `TIMING_ROUNDS` rounds, so that a change in the machine's speed falls
    on all of them alike."""
    frames = jnp.asarray(te["frames"])
    samples = {name: [] for name in runs}
    for _ in range(TIMING_ROUNDS):
        for name, r in runs.items():
            trk = r["tracker"]
            init = H.initial_population(trk.model, te["s_true"][0], trk.n_particles)
            t0 = time.perf_counter()
            jax.block_until_ready(trk.run(r["key"], frames, init).modal_shape)
            samples[name].append(1e3 * (time.perf_counter() - t0) / len(frames))
    return {name: float(np.median(v)) for name, v in samples.items()}


def run_asm(hpdm, te) -> dict:
    s0 = jnp.asarray(te["s_true"][0])
    out = fit.asm_track(hpdm, jnp.asarray(te["frames"]), track.pose_of(s0), s0[4:],
                        measure=MEASURE)
    return {"shapes": np.asarray(out.shape), "fitness": np.asarray(out.fitness)}


def score(run: dict, te: dict) -> dict:
    run["errors"] = H.errors(run["shapes"], te["seq"])
    run.update(per_change(run["errors"], te, run["fitness"]))
    return run


def select_noise(key, sz: dict) -> dict:
    """The shape noise of each stochastic tracker by one rule: the sweep value with the most
    tracked frames on a validation sequence of the first training key."""
    if not sz["sweep"]:
        return {"fp_shape_sd": 0.3, "markov_spread": dict.fromkeys(MARKOVS, 1.0),
                "sweep": None}
    k_train, k_val = jax.random.split(jax.random.fold_in(key, 0))
    tr = H.train(k_train, sz["n_train"])
    hpdm = tr["hpdm"]
    val = sequence(k_val, hpdm, sz["n_test"])
    table = {"Fokker-Planck": {}, **{m: {} for m in MARKOVS}}
    for sd in FP_SWEEP:
        dyn = track.FokkerPlanck.untrained(hpdm, pose_sd=POSE_SD, shape_sd=sd)
        r = score(run_stochastic(condensation(hpdm, dyn, sz["n_particles"]), k_val, val), val)
        table["Fokker-Planck"][sd] = r["tracked_fraction"]
    for name in MARKOVS:
        for spread in MARKOV_SWEEP:
            dyn = markov_dynamics(name, tr, spread)
            r = score(run_stochastic(condensation(hpdm, dyn, sz["n_particles"]), k_val, val),
                      val)
            table[name][spread] = r["tracked_fraction"]
    best = {n: max(v, key=v.get) for n, v in table.items()}
    return {"fp_shape_sd": best["Fokker-Planck"],
            "markov_spread": {m: best[m] for m in MARKOVS},
            "sweep": {n: {str(k): v for k, v in t.items()} for n, t in table.items()}}


def markov_dynamics(name: str, tr: dict, spread: float) -> track.MarkovDynamics:
    """The thesis's propagation (eq 5.4), or with the learned pose at a jump."""
    if name == "Markov":
        return track.MarkovDynamics.fit(tr["hpdm"], tr["b_sequences"], pose_sd=POSE_SD,
                                        spread=spread)
    return track.MarkovDynamics.fit(tr["hpdm"], tr["s_sequences"], pose_sd=POSE_SD,
                                    spread=spread, jump_pose=True)


def one_key(key, sz: dict, noise: dict, trackers=TRACKERS, keep_populations=False,
            timed=False) -> dict:
    """Train on one key, track its unseen test sequence with every tracker."""
    k_train, k_test, k_run = jax.random.split(key, 3)
    tr = H.train(k_train, sz["n_train"])
    hpdm = tr["hpdm"]
    te = sequence(k_test, hpdm, sz["n_test"])
    fp = track.FokkerPlanck.untrained(hpdm, pose_sd=POSE_SD, shape_sd=noise["fp_shape_sd"])
    dyn = {"Fokker-Planck": fp, **{m: markov_dynamics(m, tr, noise["markov_spread"][m])
                                   for m in MARKOVS}}
    markov = dyn["Markov"]
    n, (n_hybrid, budget) = sz["n_particles"], sz["hybrid"]
    out = {"train": tr, "test": te, "markov": markov, "trackers": {}}
    for i, name in enumerate(trackers):
        k = jax.random.fold_in(k_run, i)
        if name == "ASM":
            r = run_asm(hpdm, te)
        elif name.startswith("hybrid "):
            r = run_stochastic(hybrid(hpdm, dyn[name.split(" ", 1)[1]], n_hybrid, budget), k, te)
        else:
            r = run_stochastic(condensation(hpdm, dyn[name], n), k, te, keep_populations)
        out["trackers"][name] = score(r, te)
    if timed:
        stochastic = {n: r for n, r in out["trackers"].items() if "tracker" in r}
        for name, ms in timings(stochastic, te).items():
            out["trackers"][name]["ms_per_frame"] = ms
    out["coverage"] = coverage(out, {
        **dyn, "Fokker-Planck shape_sd 0.3": track.FokkerPlanck.untrained(hpdm, pose_sd=POSE_SD)},
        jax.random.fold_in(k_run, 99))
    out["jumps"] = jump_sizes(hpdm, te)
    out["pose_jumps"] = pose_jumps(te)
    return out


def pose_jumps(te) -> list[list[float]]:
    """Each change's pose change `|Δ(t_x, t_y, log s, θ)|` from the frame before it starts
    to 2 frames after it has completed (the true states': the model fitted to the true
    silhouette)."""
    s_true = np.asarray(te["s_true"])
    out = []
    for c in np.asarray(te["changes"]):
        a, b = int(c) - 1, int(c) + data.SUDDEN_FRAMES + 2
        if a >= 0 and b < len(s_true):
            out.append(np.abs(s_true[b, :track.POSE_DIM] - s_true[a, :track.POSE_DIM]).tolist())
    return out


def jump_sizes(hpdm, te) -> list[float]:
    """Each completed change's jump, `|b_after - b_before|` over `|σ_b|` (the norm of the
    shape parameters' training s.d.): how far the shape moves against the model's spread."""
    s_true = np.asarray(te["s_true"])
    scale = float(np.linalg.norm(np.asarray(hpdm.param_sd)))
    out = []
    for c in np.asarray(te["done"]):
        if c >= len(s_true):
            continue
        a, b = int(c) - 1 - data.SUDDEN_FRAMES, min(int(c) + 2, len(s_true) - 1)
        d = np.linalg.norm(s_true[b, track.POSE_DIM:] - s_true[a, track.POSE_DIM:])
        out.append(float(d / scale) if a >= 0 and np.isfinite(d) else float("nan"))
    return out


COVERAGE_PARTICLES = 2000
COVERAGE_QUANTILE = 0.05


def _coverage_one(hpdm, dyn, key, s_before, s_after, n_steps: int):
    """How near the propagation's prediction comes to the new shape: `COVERAGE_PARTICLES`
    draws, `n_steps` frames on from the true state before a change with no image (each step
    constrained as the tracker does), their mean landmark distance (px) to the true state
    after it, the `COVERAGE_QUANTILE` quantile (how near the best 5% come): with their own
    pose, and with the true pose put in (the shape's share of the miss)."""
    n = COVERAGE_PARTICLES
    pop = H.initial_population(hpdm, s_before, n)
    for k in jax.random.split(key, n_steps):
        pop = dyn.propagate_many(k, pop)
        b = jax.vmap(hpdm.constrain)(pop.s[:, track.POSE_DIM:])
        pop = track.Particles(pop.s.at[:, track.POSE_DIM:].set(b), pop.s_prev, pop.patch)
    target = track.shapes_of(hpdm, s_after[None])[0]

    def near(states):
        d = jnp.linalg.norm(track.shapes_of(hpdm, states) - target, axis=-1).mean(-1)
        return jnp.quantile(d, COVERAGE_QUANTILE)

    with_true_pose = pop.s.at[:, :track.POSE_DIM].set(s_after[:track.POSE_DIM])
    return near(pop.s), near(with_true_pose)


_coverage_jit = jax.jit(_coverage_one, static_argnums=(5,))


def coverage(key_run: dict, dynamics: dict, key) -> dict:
    """`_coverage_one` at every change of one key's test sequence: the propagation's
    prediction over the change (from the frame before it starts to 3 frames after it has
    completed), for each of `dynamics` (name -> dynamics)."""
    te = key_run["test"]
    s_true = np.asarray(te["s_true"])
    hpdm = key_run["train"]["hpdm"]
    n_steps = data.SUDDEN_FRAMES + 4
    out = {name: {"own_pose": [], "true_pose": []} for name in dynamics}
    for i, c in enumerate(np.asarray(te["changes"])):
        a, b = int(c) - 1, int(c) - 1 + n_steps
        if a < 0 or b >= len(s_true) or not (np.isfinite(s_true[a]).all()
                                             and np.isfinite(s_true[b]).all()):
            continue
        for j, (name, dyn) in enumerate(dynamics.items()):
            own, true = _coverage_jit(hpdm, dyn, jax.random.fold_in(key, 100 * i + j),
                                      jnp.asarray(s_true[a]), jnp.asarray(s_true[b]), n_steps)
            out[name]["own_pose"].append(float(own))
            out[name]["true_pose"].append(float(true))
    return out


def pooled(keys: list[dict]) -> dict:
    """Each tracker's per-change and per-key numbers pooled over the keys."""
    out = {}
    for name in keys[0]["trackers"]:
        rs = [k["trackers"][name] for k in keys]
        out[name] = {
            "recovery_frames": sum((r["recovery_frames"] for r in rs), []),
            "recovered": sum((r["recovered"] for r in rs), []),
            "error_after_px": sum((r["error_after_px"] for r in rs), []),
            "fitness_after": sum((r["fitness_after"] for r in rs), []),
            "error_between_px": sum((r["error_between_px"] for r in rs), []),
            "tracked_fraction": [r["tracked_fraction"] for r in rs],
            "ms_per_frame": [r.get("ms_per_frame", np.nan) for r in rs]}
    out["_jumps"] = sum((k["jumps"] for k in keys), [])
    out["_pose_jumps"] = sum((k["pose_jumps"] for k in keys), [])
    out["_coverage"] = {name: {w: sum((k["coverage"][name][w] for k in keys), [])
                               for w in ("own_pose", "true_pose")}
                        for name in keys[0]["coverage"]}
    return out


def by_jump(pool: dict) -> list[list]:
    """Markov - Fokker-Planck frames to recover for the changes below and above the median
    jump (plain and hybrid)."""
    jumps = np.asarray(pool["_jumps"], np.float64)
    median = float(np.nanmedian(jumps))
    rows = []
    for label, mask in ((f"jump <= {median:.2f}", jumps <= median),
                        (f"jump > {median:.2f}", jumps > median)):
        row = [label, int(mask.sum())]
        for prefix in ("", "hybrid "):
            mk = np.asarray(pool[prefix + "Markov"]["recovery_frames"])[mask]
            fp = np.asarray(pool[prefix + "Fokker-Planck"]["recovery_frames"])[mask]
            d = _claims.paired_interval(mk, fp)
            row.append(f"{d[0]:+.1f} [{d[1]:+.1f}, {d[2]:+.1f}]")
        rows.append(row)
    return rows


def summary_rows(pool: dict) -> list[list]:
    rows = []
    for name, p in pool.items():
        if name.startswith("_"):
            continue
        tf = _claims.mean_interval(p["tracked_fraction"])
        rf = _claims.mean_interval(p["recovery_frames"])
        ea = _claims.mean_interval(p["error_after_px"])
        eb = _claims.mean_interval(p["error_between_px"])
        fa = _claims.mean_interval(p["fitness_after"])
        rows.append([name, f"{tf[0]:.2f} [{tf[1]:.2f}, {tf[2]:.2f}]",
                     f"{np.mean(p['recovered']):.2f}",
                     f"{rf[0]:.1f} [{rf[1]:.1f}, {rf[2]:.1f}]",
                     f"{ea[0]:.2f} [{ea[1]:.2f}, {ea[2]:.2f}]",
                     f"{eb[0]:.2f} [{eb[1]:.2f}, {eb[2]:.2f}]",
                     f"{fa[0]:.3f} [{fa[1]:.3f}, {fa[2]:.3f}]",
                     f"{np.nanmean(p['ms_per_frame']):.1f}"])
    return rows


def recovery_claim(text: str, markov, fokker_planck, tested: bool, note: str) -> dict:
    """Markov recovers in fewer frames than Fokker-Planck: held when the paired
    difference's 95% interval is below 0."""
    d = _claims.paired_interval(markov, fokker_planck)
    return _claims.claim(
        text, "Markov quickly back to full fitness, Fokker-Planck only partly", d[0],
        interval=d[1:], held=d[2] < 0, tested=tested,
        note=f"mean paired difference in frames to recover (Markov - Fokker-Planck; held if "
             f"the interval is below 0); {note}")


def claims(pool: dict, n_keys: int, quick: bool) -> list[dict]:
    """The thesis's Fig 5.5 claims from the pooled numbers (see the module docstring)."""
    n_changes = len(pool["Markov"]["recovery_frames"])
    tested = not quick and n_keys >= MIN_KEYS and n_changes >= MIN_CHANGES
    size = f"{n_keys} keys, {n_changes} changes"
    rec = {n: float(np.mean(p["recovered"])) for n, p in pool.items() if not n.startswith("_")}
    out = [_claims.claim(
        "ASM cannot follow the sudden changes: it recovers fewer than Fokker-Planck and Markov",
        "ASM lost, CONDENSATION recovers", rec["ASM"],
        held=rec["ASM"] < min(rec["Fokker-Planck"], rec["Markov"]), tested=tested,
        note=f"fraction of changes recovered; Fokker-Planck {rec['Fokker-Planck']:.2f}, "
             f"Markov {rec['Markov']:.2f}; {size}")]
    for prefix in ("", "hybrid "):
        for markov in MARKOVS:
            name, fp = prefix + markov, pool[prefix + "Fokker-Planck"]
            if name not in pool:
                continue
            mk = pool[name]
            label = f"{name} (eq 5.4)" if markov == "Markov" else name
            out.append(recovery_claim(
                f"{label} recovers from a sudden change in fewer frames than "
                f"{prefix}untrained Fokker-Planck", mk["recovery_frames"],
                fp["recovery_frames"], tested, size))
            b = _claims.paired_interval(mk["error_between_px"], fp["error_between_px"])
            out.append(_claims.claim(
                f"{label} as precise as {prefix}Fokker-Planck between changes",
                "(equal or better)", b[0], interval=b[1:], held=b[2] <= 0.25, tested=tested,
                note="mean paired difference in median error between changes, px (held if "
                     "the interval's top is at most +0.25 px)"))
    t = np.nanmean(pool["Markov"]["ms_per_frame"]) / np.nanmean(
        pool["Fokker-Planck"]["ms_per_frame"])
    out.append(_claims.claim(
        "Markov costs no more per frame than Fokker-Planck at equal particles (so the "
        "equal-particle comparison is an equal-time one)", "(not stated)", t,
        held=t <= 1.1, tested=not quick,
        note="time per frame, Markov / Fokker-Planck (held at <= 1.1)"))
    return out


def experiment(key, sz: dict, n_keys: int, trackers=TRACKERS, keep_populations=False):
    noise = select_noise(key, sz)
    keys = [one_key(jax.random.fold_in(key, 1000 + i), sz, noise, trackers, keep_populations,
                    timed=i == 0) for i in range(n_keys)]
    return noise, keys


def plot(path, ex):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    te = ex["test"]
    fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    for name, r in ex["trackers"].items():
        axes[0].plot(r["fitness"], label=name, lw=1)
        axes[1].plot(r["errors"], label=name, lw=1)
    axes[1].plot(te["floor"], color="0.6", lw=0.8, ls=":", label="model floor")
    axes[1].plot(thresholds(te["floor"]), color="k", ls="--", lw=0.8, label="threshold")
    for ax in axes:
        for c in te["done"]:
            ax.axvline(c, color="0.85", lw=0.8, zorder=0)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("modal fitness")
    axes[1].set_ylabel("contour error (px)")
    axes[1].set_ylim(0, 20)
    axes[1].set_xlabel("frame (grey lines: sudden changes completed)")
    axes[0].legend(fontsize=8, ncol=3)
    axes[0].set_title("Fig 5.5: tracking an unseen sequence with sudden shape changes (key 0)",
                      fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def keyed_args(doc: str, sizes_of) -> tuple:
    """The command line of a benchmark run over many keys: `(args, sizes, n_keys)`."""
    p = _common.parser(doc.splitlines()[0])
    p.add_argument("--keys", type=int, help="keys (training + test sequence pairs)")
    args = p.parse_args()
    sz = sizes_of(args.quick)
    return args, sz, args.keys or sz["n_keys"]


def main():
    args, sz, n_keys = keyed_args(__doc__, sizes)
    t0 = time.perf_counter()
    noise, keys = experiment(jax.random.key(args.seed), sz, n_keys)
    pool = pooled(keys)
    if noise["sweep"]:
        print("shape noise by the best tracked fraction on a validation sequence:",
              {n: v for n, v in noise["sweep"].items()})
    print(f"chosen: Fokker-Planck shape_sd {noise['fp_shape_sd']}, Markov spread "
          f"{noise['markov_spread']}; {n_keys} keys x {sz['n_test']} frames, "
          f"{len(pool['Markov']['recovery_frames'])} sudden changes; {sz['n_particles']} "
          f"particles (hybrids {sz['hybrid'][0]} particles, {sz['hybrid'][1]} ASM iterations)")
    print(_common.table(summary_rows(pool), [
        "tracker", "frames tracked", "changes recovered", "frames to recover",
        f"error {AFTER} frames after px", "error between px", f"fitness {AFTER} frames after",
        "ms / frame"]))
    floor = float(np.nanmedian(np.concatenate([k["test"]["floor"] for k in keys])))
    print(f"model floor (true silhouette fitted by the model): median {floor:.2f} px; "
          f"intervals 95% over keys or changes")
    print("the propagation's prediction over a change (no image; from the frame before it to "
          f"{data.SUDDEN_FRAMES + 4} frames on): how near the best {COVERAGE_QUANTILE:.0%} of "
          f"{COVERAGE_PARTICLES} draws come to the true shape, mean landmark distance px:")
    cov_rows = []
    for name, c in pool["_coverage"].items():
        own, true = _claims.mean_interval(c["own_pose"]), _claims.mean_interval(c["true_pose"])
        cov_rows.append([name, f"{own[0]:.2f} [{own[1]:.2f}, {own[2]:.2f}]",
                         f"{true[0]:.2f} [{true[1]:.2f}, {true[2]:.2f}]"])
    print(_common.table(cov_rows, ["dynamics", "own pose", "true pose put in"]))
    pj = np.nanmean(np.asarray(pool["_pose_jumps"], np.float64), axis=0)
    print(f"the pose over a change (true states): mean |Δ| t_x {pj[0]:.1f} px, t_y {pj[1]:.1f} "
          f"px, log s {pj[2]:.3f}, θ {pj[3]:.3f} rad; pose noise a frame {POSE_SD}")
    print("frames to recover, Markov - Fokker-Planck, by the change's jump (|Δb| / |σ_b|):")
    print(_common.table(by_jump(pool), ["changes", "n", "plain", "hybrid"]))
    cl = _claims.report(claims(pool, n_keys, args.quick))
    payload = {"experiment": "fig5_5", "quick": args.quick, "sizes": sz, "n_keys": n_keys,
               "threshold_px": THRESHOLD_PX, "floor_margin_px": FLOOR_MARGIN_PX,
               "pose_sd": POSE_SD, "likelihood": LIKELIHOOD, "noise": noise,
               "model_floor_median_px": floor, "claims": cl,
               "results": {n: p for n, p in pool.items() if not n.startswith("_")},
               "jumps": pool["_jumps"], "pose_jumps": pool["_pose_jumps"],
               "coverage": pool["_coverage"],
               "seconds_total": time.perf_counter() - t0}
    _common.write_json(args.json, payload)
    if args.plot:
        plot(args.plot, keys[0])


if __name__ == "__main__":
    main()
