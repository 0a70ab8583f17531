"""Fig 3.11 (Heap 1998, §3.4.2): how accurately the 'annotator' finds a pivot.

A fixed body with one pivoting arm (`jaxshape.data.pivoting_arm`; Fig 3.10 is lost, so
its body is our reading: a 100 x 60 px rectangle, an 80 x 16 px arm). Each trial is a training
set of `E` examples with the arm at angles of s.d. `σ_a` and Gaussian landmark noise of s.d.
`σ_n`; the annotator runs on it and the error is the mean distance, over the examples, of the
pivot it found from the true one. Sweeps as in the thesis:

- (a) `σ_a` in {6, 8, 12, 16, 24, 32} degrees x `σ_n` in {0.5, 1, 2, 3, 5} px at `P = 32`,
  `E = 20` (the thesis's values are lost with its figure; below 5 degrees its own
  acceptance test, a relative-angle s.d. of at least 5 degrees, rejects the pivot by design);
- (b) `E` in {5, ..., 50} at `P = 32` and `P` in {8, 16, 32, 64} at `E = 20`, with
  `σ_n = 3` px, `σ_a = 8` degrees.

300 trials per setting; `--quick`: `σ_a` in {8, 16} x `σ_n` in {1, 3}, `E` in {10, 20}, `P` in
{16, 32}, 4 trials per setting (every size is compiled apart, so few sizes, and small ones).

Trials are generated vmapped over keys and the annotator runs batched over them
(`annotator_batch`). Its set-inclusion threshold is set from the known noise
(`rigid_threshold_for_noise`, 1.5 times a rigid pair's expected `D`): the thesis's threshold
is fixed per data set, and no one value both forms sets at 5 px of noise and separates the
parts at 0.5 px. The static base set is off (`--static-threshold 0`): it exists for a main
body that needs a looser threshold than its parts (the palm, §3.3.2.1), whereas this body
and arm are equally rigid, and at small angles the arm's landmarks near the pivot move by
less than 1.5% of the model size, join the base set and make a mixed root. The other
thresholds are the thesis's (5 px, 5 degrees, 0.1).

Where the annotator accepts no pivot the trial counts as a failure; errors are over the
other trials: mean with 95% confidence limits (1.96 standard errors), and the median, since
a wrong pivot (between two pieces of the body, or with a set mixing body and arm) counts
with its full error. The pivot reported is the one the most landmarks are polar about (the
thesis's "single pivot"). For comparison, `given sets` is the pivot of eqs 3.4-3.9 between
the true body and arm, which isolates the pivot solve from set finding.

Usage: python benchmarks/fig3_11.py [--quick] [--json PATH] [--plot PATH] [--trials N]
       [--min-angle-sd DEG] [--static-threshold FRACTION] [--control-sigma-a DEG]
"""

from __future__ import annotations

import collections
import sys
import time

import _claims
import _common
import jax
import jax.numpy as jnp
import numpy as np

from jaxshape import data
from jaxshape.models import pivots

TRUE_PIVOT = np.array([50.0, 0.0])


def main_pivot_error(result) -> float | None:
    """Error of the pivot the most landmarks are polar about, taken from the largest child
    set that uses it; None when no pivot was accepted."""
    if not result.parents:
        return None
    m = result.mapping
    support = collections.Counter(m.centre[p] for p in m.polar_landmarks)
    children = list(result.pivot_landmark)
    if support:          # (every child's landmarks may also lie in earlier sets: none polar)
        best = max(support.items(), key=lambda kv: (kv[1], -kv[0]))[0]
        children = [c for c in children if result.pivot_landmark[c] == best]
    child = max(children, key=lambda c: (len(result.rigid_sets[c]), -c))
    return float(np.linalg.norm(result.pivots[child] - TRUE_PIVOT, axis=-1).mean())


def trials(key, sigma_a, sigma_n, e, p, n):
    keys = jax.random.split(key, n)
    return jax.vmap(lambda k: data.pivoting_arm(k, sigma_a, sigma_n, e, p).shapes)(keys)


@jax.jit
def given_sets_error(shapes, masks):
    stats = jax.vmap(pivots.pair_pivots, in_axes=(0, None, None))(shapes, masks, 1e-6)
    return jnp.mean(jnp.linalg.norm(stats.pivot[:, 0, 1] - TRUE_PIVOT, axis=-1), axis=-1)


def summary(values) -> dict:
    v = np.asarray([x for x in values if x is not None], np.float64)
    n = len(values)
    out = {"n_trials": n, "failure_rate": 1.0 - len(v) / n if n else float("nan")}
    if len(v):
        half = 1.96 * v.std(ddof=1) / np.sqrt(len(v)) if len(v) > 1 else 0.0
        out.update(mean=float(v.mean()), ci95=float(half), median=float(np.median(v)))
    return out


def run_setting(key, sigma_a, sigma_n, e, p, n_trials, chunk, options) -> dict:
    errors, given = [], []
    t0 = time.perf_counter()
    masks = jnp.asarray(np.stack([np.arange(p) < p // 2, np.arange(p) >= p // 2]))
    for c in range(0, n_trials, chunk):
        shapes = trials(jax.random.fold_in(key, c), sigma_a, sigma_n, e, p, chunk)
        # the threshold a user who knows the noise would set, pooled over the trials
        threshold = pivots.rigid_threshold_for_noise(shapes.reshape(-1, p, 2), sigma_n)
        results = pivots.annotator_batch(shapes, rigid_threshold=threshold, **options)
        errors += [main_pivot_error(r) for r in results]
        given += np.asarray(given_sets_error(shapes, masks)).tolist()
    errors, given = errors[:n_trials], given[:n_trials]
    print(f"  σa {sigma_a:g}°, σn {sigma_n:g} px, E {e}, P {p}: {len(errors)} trials in "
          f"{time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    out = {"sigma_a_deg": sigma_a, "sigma_n_px": sigma_n, "n_examples": e, "n_landmarks": p,
           "annotator": summary(errors), "given_sets": summary(given),
           "seconds_per_trial": (time.perf_counter() - t0) / max(len(errors), 1)}
    return out


def fmt(s: dict, median: bool = False) -> str:
    if "mean" not in s:
        return "-"
    text = f"{s['mean']:.2f}±{s['ci95']:.2f}"
    return f"{text} ({s['median']:.2f})" if median else text


def falls(values, strict=True) -> bool:
    """Whether a sequence of means falls from its first to its last value, and (strict)
    at every step."""
    v = [x for x in values if x is not None and np.isfinite(x)]
    if len(v) < 2:
        return False
    return all(b < a for a, b in zip(v, v[1:])) if strict else v[-1] < v[0]


def mean_of(setting, which="annotator", stat="mean"):
    return setting[which].get(stat)


def _change(a: dict, b: dict):
    """The annotator's mean error at setting `b` less that at `a`, with the 95% half-width
    of the difference of two independent means; None where either has no mean."""
    a, b = a["annotator"], b["annotator"]
    if "mean" not in a or "mean" not in b:
        return None
    return b["mean"] - a["mean"], float(np.hypot(a["ci95"], b["ci95"]))


def _ends(settings: list[dict]):
    """The change from the first to the last of `settings` that has a mean."""
    have = [s for s in settings if "mean" in s["annotator"]]
    return _change(have[0], have[-1]) if len(have) >= 2 else None


def _worst(changes: list):
    """The largest (least falling) of `changes`; None if any is missing."""
    return None if not changes or None in changes else max(changes, key=lambda c: c[0])


def _fall_claim(text: str, thesis: str, change, note: str, quick: bool) -> dict:
    if change is None:
        return _claims.claim(text, thesis, float("nan"), held=False, tested=not quick,
                             note=f"a setting with no accepted pivot; {note}")
    d, half = change
    return _claims.claim(text, thesis, d, held=d < 0, interval=(d - half, d + half),
                         tested=not quick, note=note)


def claims(results: dict, quick: bool) -> list[dict]:
    """The thesis's trends of Fig 3.11 in the annotator's mean pivot error, from the sweeps as
    the JSON holds them (`sweep_a`, `sweep_E`, `sweep_P`: lists of `run_setting` records).
    Each is a change between two settings (px; negative: the error falls) with the 95%
    interval of a difference of two independent means. A --quick run has two values per
    sweep and a few trials per setting: it tests none of them."""
    grid = {(s["sigma_a_deg"], s["sigma_n_px"]): s for s in results["sweep_a"]}
    sigma_as = sorted({k[0] for k in grid})
    sigma_ns = sorted({k[1] for k in grid})
    by_e = sorted(results["sweep_E"], key=lambda s: s["n_examples"])
    by_p = sorted(results["sweep_P"], key=lambda s: s["n_landmarks"])
    out = []
    d = _worst([_ends([grid[(sa, sn)] for sa in sigma_as]) for sn in sigma_ns])
    out.append(_fall_claim(
        "annotator's pivot error falls as the angle spread rises", "falls", d,
        f"the least fall from σa {sigma_as[0]:g} to {sigma_as[-1]:g} deg over σn; held if "
        f"it falls at every σn", quick))
    d = _worst([_ends([grid[(sa, sn)] for sn in sigma_ns[::-1]]) for sa in sigma_as])
    out.append(_fall_claim(
        "annotator's pivot error falls as the landmark noise falls", "falls", d,
        f"the least fall from σn {sigma_ns[-1]:g} to {sigma_ns[0]:g} px over σa; held if "
        f"it falls at every σa", quick))
    d = _ends(by_e)
    out.append(_fall_claim(
        "annotator's pivot error falls with the number of examples E", "falls", d,
        f"from E = {by_e[0]['n_examples']} to {by_e[-1]['n_examples']}", quick))
    e_means = [s["annotator"].get("mean") for s in by_e]
    late = [s["annotator"].get("mean") for s in by_e if s["n_examples"] >= 25]
    ok = (d is not None and d[0] < 0 and len(late) >= 2 and None not in late
          and e_means[0] is not None and e_means[0] > late[-1])
    share = (late[0] - late[-1]) / (e_means[0] - late[-1]) if ok else float("nan")
    out.append(_claims.claim(
        "little gain in the annotator's pivot error above E = 25", "little above E≈25",
        share, held=bool(ok and share < 0.25), tested=not quick,
        note="the fall from the first E >= 25 to the largest E as a share of the fall from the "
             "smallest E to the largest; held under 0.25"))
    steps = [_change(a, b) for a, b in zip(by_p, by_p[1:])]
    d = _worst(steps)
    out.append(_fall_claim(
        "annotator's pivot error falls steadily with the number of landmarks P",
        "falls steadily", d,
        f"the least fall of a step over P = {', '.join(str(s['n_landmarks']) for s in by_p)}; "
        f"held if it falls at every step", quick))
    return out


def main():
    p = _common.parser(__doc__.splitlines()[0])
    p.add_argument("--trials", type=int, default=None, help="trials per setting")
    p.add_argument("--min-angle-sd", type=float, default=5.0,
                   help="least relative-angle s.d. of an accepted pivot, degrees (thesis: 5)")
    p.add_argument("--static-threshold", type=float, default=0.0,
                   help="static base-set threshold, fraction of the model size (thesis: 0.015)")
    p.add_argument("--control-sigma-a", type=float, default=8.0,
                   help="σa of sweep (b), degrees (thesis: 8)")
    args = p.parse_args()
    if args.quick:
        sigma_as, sigma_ns = [8.0, 16.0], [1.0, 3.0]
        es, ps = [10, 20], [16, 32]
        n_trials = args.trials or 4
    else:
        sigma_as, sigma_ns = [6.0, 8.0, 12.0, 16.0, 24.0, 32.0], [0.5, 1.0, 2.0, 3.0, 5.0]
        es, ps = [5, 10, 15, 20, 25, 30, 40, 50], [8, 16, 32, 64]
        n_trials = args.trials or 300
    chunk = min(n_trials, 100)
    key = jax.random.key(args.seed)
    options = {"min_angle_sd_deg": args.min_angle_sd, "static_threshold": args.static_threshold}

    grid = {}
    for i, sa in enumerate(sigma_as):
        for j, sn in enumerate(sigma_ns):
            grid[(sa, sn)] = run_setting(jax.random.fold_in(key, 100 * i + j), sa, sn, 20, 32,
                                         n_trials, chunk, options)
    control = (args.control_sigma_a, 3.0)
    by_e, by_p = {}, {}
    for e in es:
        by_e[e] = run_setting(jax.random.fold_in(key, 10_000 + e), *control, e, 32, n_trials,
                              chunk, options)
    for pp in ps:
        by_p[pp] = (by_e[20] if pp == 32 and 20 in by_e else
                    run_setting(jax.random.fold_in(key, 20_000 + pp), *control, 20, pp,
                                n_trials, chunk, options))

    print(f"(a) annotator: mean pivot error in px ± 95% limits (median) [failure rate]; "
          f"P = 32, E = 20; {n_trials} trials per setting")
    rows = [[f"{sa:g}"] + [f"{fmt(grid[(sa, sn)]['annotator'], median=True)} "
                           f"[{grid[(sa, sn)]['annotator']['failure_rate']:.0%}]"
                           for sn in sigma_ns] for sa in sigma_as]
    print(_common.table(rows, ["σa (deg) \\ σn (px)"] + [f"{sn:g}" for sn in sigma_ns]))
    rows = [[f"{sa:g}"] + [fmt(grid[(sa, sn)]["given_sets"]) for sn in sigma_ns]
            for sa in sigma_as]
    print("(a') the same with the true body and arm as the rigid sets")
    print(_common.table(rows, ["σa (deg) \\ σn (px)"] + [f"{sn:g}" for sn in sigma_ns]))
    print(f"(b) σn = {control[1]:g} px, σa = {control[0]:g} deg")
    rows = [[f"{e}", "32", fmt(s["annotator"], median=True),
             f"{s['annotator']['failure_rate']:.0%}", fmt(s["given_sets"])]
            for e, s in by_e.items()]
    rows += [["20", f"{pp}", fmt(s["annotator"], median=True),
              f"{s['annotator']['failure_rate']:.0%}", fmt(s["given_sets"])]
             for pp, s in by_p.items()]
    print(_common.table(rows, ["E", "P", "annotator (median)", "failures", "given sets"]))

    def trends(which, stat="mean"):
        def at(setting):
            return mean_of(setting, which, stat)

        angle = all(falls([at(grid[(sa, sn)]) for sa in sigma_as], strict=False)
                    for sn in sigma_ns)
        noise = all(falls([at(grid[(sa, sn)]) for sn in sigma_ns][::-1], strict=False)
                    for sa in sigma_as)
        e_means = [at(by_e[e]) for e in es]
        e_falls = falls(e_means, strict=False)
        late = [at(by_e[e]) for e in es if e >= 25]
        early = e_means[0]
        e_levels = (e_falls and len(late) >= 2 and None not in late and early is not None
                    and (late[0] - late[-1]) < 0.25 * (early - late[-1]))
        p_falls = falls([at(by_p[pp]) for pp in ps], strict=True)
        return {"falls_as_sigma_a_rises": angle, "rises_with_sigma_n": noise,
                "falls_with_E": e_falls, "little_gain_above_E_25": bool(e_levels),
                "falls_steadily_with_P": p_falls}

    found, typical, given = (trends("annotator"), trends("annotator", "median"),
                             trends("given_sets"))

    def words(t):
        return ", ".join(f"{k.replace('_', ' ')} {'yes' if v else 'no'}" for k, v in t.items())

    held = all(found.values())
    fail_a = np.mean([s["annotator"]["failure_rate"] for s in grid.values()])
    fail_e = np.mean([s["annotator"]["failure_rate"] for s in by_e.values()])
    print(f"trends of the annotator's mean error: {words(found)}; its median: {words(typical)};"
          f" with the true sets: {words(given)} (no pivot accepted in {fail_a:.0%} of the "
          f"trials of (a), {fail_e:.0%} of the E sweep)")
    sweeps = {"sweep_a": [grid[k] for k in grid], "sweep_E": list(by_e.values()),
              "sweep_P": list(by_p.values())}
    claim_list = _claims.report(claims(sweeps, args.quick))

    if args.plot:
        plot(grid, by_e, by_p, sigma_as, sigma_ns, args.plot)
    _common.write_json(args.json, {
        "experiment": "fig3_11",
        "params": {"quick": args.quick, "seed": args.seed, "trials_per_setting": n_trials,
                   "sigma_a_deg": sigma_as, "sigma_n_px": sigma_ns, "E": es, "P": ps,
                   "control_sigma_a_deg": control[0], "control_sigma_n_px": control[1],
                   "min_angle_sd_deg": args.min_angle_sd,
                   "static_threshold": args.static_threshold,
                   "rigid_threshold": "rigid_threshold_for_noise(shapes, sigma_n), factor 2"},
        **sweeps,
        "trends_annotator": found, "trends_annotator_median": typical,
        "trends_given_sets": given,
        "claims": claim_list, "quick": args.quick,
        "outcome": "\n".join(_claims.line(c) for c in claim_list), "outcome_held": held,
        "thesis": "error falls as σa rises and σn falls; falls with E but little above E≈25; "
                  "falls steadily with P",
    })


def plot(grid, by_e, by_p, sigma_as, sigma_ns, path):
    from jaxshape.viz import _pyplot, save_figure

    plt = _pyplot()
    fig, (ax_a, ax_b) = plt.subplots(1, 2, figsize=(10, 4))
    for sa in sigma_as:
        s = [grid[(sa, sn)]["annotator"] for sn in sigma_ns]
        x = [sn for sn, v in zip(sigma_ns, s) if "mean" in v]
        ax_a.errorbar(x, [v["mean"] for v in s if "mean" in v],
                      yerr=[v["ci95"] for v in s if "mean" in v], marker="o", ms=3, capsize=2,
                      label=f"σa = {sa:g}°")
    ax_a.set_xlabel("noise σn (px)")
    ax_a.set_ylabel("mean pivot error (px)")
    ax_a.set_title("(a) P = 32, E = 20", fontsize=9)
    ax_a.set_yscale("log")
    ax_a.legend(fontsize=7)
    for (name, sweep), colour in zip((("training examples E (P = 32)", by_e),
                                      ("landmarks P (E = 20)", by_p)), ("tab:blue", "tab:green")):
        keys = [k for k, v in sweep.items() if "mean" in v["annotator"]]
        ax_b.errorbar(keys, [sweep[k]["annotator"]["mean"] for k in keys],
                      yerr=[sweep[k]["annotator"]["ci95"] for k in keys], marker="o", ms=3,
                      capsize=2, color=colour, label=name)
        ax_b.plot(list(sweep), [sweep[k]["given_sets"].get("mean", np.nan) for k in sweep],
                  ls=":", marker=".", color=colour, label=f"{name}, true sets")
    ax_b.set_xlabel("E or P")
    ax_b.set_ylabel("mean pivot error (px)")
    ax_b.set_title("(b) σn = 3 px, σa = 8°", fontsize=9)
    ax_b.set_yscale("log")
    ax_b.legend(fontsize=7)
    for ax in (ax_a, ax_b):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path)


if __name__ == "__main__":
    main()
