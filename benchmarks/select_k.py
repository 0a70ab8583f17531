"""Choosing the number of HPDM patches automatically, beside the thesis's k = E/10.

§4.3.1 step 3: "it seems likely that it would be possible to find a sensible value for k
automatically ... a good first guess would be k = E/10". On the 49-landmark lamp (500 training
shapes, global PCA of 99.9%), `eval.select_patches` picks k by held-out accuracy error and by the
BIC of a Gaussian mixture in the global PCA space; each choice's HPDM (O = 1.5) is scored
beside the thesis's k = E/10 = 50 by accuracy (500 fresh valid lamps) and specificity
(10,000 random points against 2,000 valid lamps), over candidates k = 5-80. `--quick`: 300
training shapes, k in {20, 30}, 200 test lamps, 2,048 points against 1,500 (the lamp sizes of
`fig4_12.py --quick`, whose compiled programs a test run then shares).

Usage: python benchmarks/select_k.py [--quick] [--json PATH]
"""

from __future__ import annotations

import _common
import jax

from jaxshape import data, eval, models


def main():
    args = _common.parser(__doc__.splitlines()[0]).parse_args()
    e = 300 if args.quick else 500
    ks = (20, 30) if args.quick else (5, 10, 15, 20, 30, 40, 50, 60, 80)
    n_truth, n_samples, n_test = (1500, 2048, 200) if args.quick else (2000, 10000, 500)
    key = jax.random.key(args.seed)
    k_train, k_truth, k_test, k_sel, k_fit, k_spec = jax.random.split(key, 6)
    train = data.lamp49(k_train, n_examples=e).shapes
    truth = data.sample_valid_lamp49(k_truth, n_truth)
    test = data.sample_valid_lamp49(k_test, n_test)
    holdout = eval.select_patches(k_sel, train, ks, variance=0.999)
    bic = eval.select_patches(k_sel, train, ks, criterion="bic", variance=0.999)
    choices = {"k = E/10 (thesis)": e // 10, "held-out accuracy": holdout.k, "mixture BIC": bic.k}
    rows, results = [], {}
    for name, k in choices.items():
        hpdm = models.HPDM.fit(k_fit, train, k=k, variance=0.999)
        acc = float(eval.accuracy(hpdm, test).percent)
        spec = float(eval.specificity(k_spec, hpdm, truth, n_samples=n_samples).error)
        results[name] = {"k": k, "accuracy_percent": acc, "specificity_error": spec}
        rows.append([name, k, f"{acc:.2f}", f"{spec:.1f}"])
    print(_common.table(rows, ["choice", "k", "accuracy D̂ %", "specificity error"]))
    print("held-out accuracy error per k:", dict(zip(ks, holdout.scores.round(3).tolist())))
    base = results["k = E/10 (thesis)"]
    ho = results["held-out accuracy"]
    outcome = (f"outcome: held-out accuracy picks k={ho['k']} "
               f"(accuracy {ho['accuracy_percent']:.2f}% vs {base['accuracy_percent']:.2f}% "
               f"at k=E/10={base['k']}, specificity "
               f"{ho['specificity_error']:.1f} vs {base['specificity_error']:.1f}); BIC picks "
               f"k={bic.k}")
    print(outcome)
    _common.write_json(args.json, {
        "experiment": "select_k", "params": {"E": e, "ks": ks, "seed": args.seed,
                                             "quick": args.quick},
        "results": results, "holdout_scores": holdout.scores.tolist(),
        "bic_scores": [float(b) for b in bic.scores], "outcome": outcome,
    })


if __name__ == "__main__":
    main()
