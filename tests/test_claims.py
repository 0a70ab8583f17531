"""The benchmarks' verdicts on the thesis's claims: `benchmarks/_claims.py`'s rules, a few
scripts' `claims` functions fed numbers that agree with the thesis and numbers that
contradict it, and the reproduction table `benchmarks/table.py` makes from the JSON files."""

import json
import math
import os
import sys

import numpy as np
import pytest

BENCHMARKS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "benchmarks")
sys.path.insert(0, os.path.abspath(BENCHMARKS))  # the scripts import `_common` and each other
try:
    import _claims
    import fig3_8_9
    import fig3_11
    import fig4_13
    import fig4_14
    import table
finally:
    sys.path.pop(0)


def verdicts(claims):
    return [c["verdict"] for c in claims]


def find(claims, words):
    """The one claim whose text holds `words`."""
    found = [c for c in claims if words in c["claim"]]
    assert len(found) == 1, (words, [c["claim"] for c in claims])
    return found[0]


# --- _claims -------------------------------------------------------------------------------

def test_claim_verdict_rules():
    assert _claims.claim("a", "1", 1.0, held=True)["verdict"] == "held"
    assert _claims.claim("a", "1", 1.0, held=False)["verdict"] == "not held"
    assert _claims.claim("a", "1", 1.0, held=np.bool_(True))["verdict"] == "held"
    assert _claims.claim("a", "1", 1.0, held=None)["verdict"] == "not tested"
    # too small a run: "not tested" whatever the numbers say, and it says why
    for held in (True, False, None):
        c = _claims.claim("a", "1", 1.0, held=held, tested=False, note="why")
        assert c["verdict"] == "not tested"
        assert c["note"].startswith(_claims.QUICK) and "why" in c["note"]
    assert _claims.claim("a", "1", 1.0, held=True, tested=False)["note"] == _claims.QUICK


def test_claim_numbers():
    c = _claims.claim("a", "~0.5x", np.float32(0.5), held=True, interval=(0.25, np.nan))
    assert c == {"claim": "a", "thesis": "~0.5x", "measured": 0.5, "interval": [0.25, None],
                 "verdict": "held", "note": ""}
    assert type(c["measured"]) is float
    for bad in (math.nan, math.inf, -np.inf, np.float64("nan")):
        assert _claims.claim("a", "1", bad, held=False)["measured"] is None
    assert _claims.claim("a", "1", None, held=None)["measured"] is None
    assert _claims.claim("a", "palm", "yes", held=True)["measured"] == "yes"
    json.dumps(c, allow_nan=False)  # what the scripts write is plain JSON


def test_report_prints_one_line_per_claim(capsys):
    claims = [_claims.claim("x is half of y", "~0.5x", 0.47, held=True, interval=(0.41, 0.53)),
              _claims.claim("z falls", "falls", math.nan, held=False, note="a note")]
    assert _claims.report(claims) is claims
    out = capsys.readouterr().out.splitlines()
    assert out == [_claims.line(c) for c in claims]
    assert out[0] == ("outcome: x is half of y: held (thesis ~0.5x; measured 0.47 "
                      "[95%: 0.41, 0.53])")
    assert out[1] == "outcome: z falls: not held (thesis falls; measured n/a; a note)"
    with pytest.raises(ValueError, match="verdict"):
        _claims.report([{**claims[0], "verdict": "did not hold"}])


def test_intervals():
    m, lo, hi = _claims.mean_interval([2.0, 2.0, np.nan, 2.0])
    assert (m, lo, hi) == (2.0, 2.0, 2.0)
    m, lo, hi = _claims.mean_interval(np.arange(20.0))
    assert lo < m == 9.5 < hi
    assert all(math.isnan(x) for x in _claims.mean_interval([np.nan]))
    m, lo, hi = _claims.paired_interval([3.0, 5.0, np.nan], [1.0, 3.0, 0.0])
    assert (m, lo, hi) == (2.0, 2.0, 2.0)


# --- fig4_13 ------------------------------------------------------------------------------

def fig4_13_results(*, hpdm_spec=40.0, cs_spec=80.0, pdm_spec=160.0, pdm_acc=0.01,
                    hpdm_acc=0.8, nearest_acc=2.0):
    ks = [20, 30, 40]
    jitter = np.array([[-0.01], [0.0], [0.01]])   # three training sets

    def per_k(v):
        return np.full((3, len(ks)), v) * (1 + jitter)

    def fixed(v):
        return np.full((3, 1), v) * (1 + jitter)

    return {"ks": ks,
            "accuracy": {fig4_13.THESIS: per_k(hpdm_acc), fig4_13.CS: per_k(0.7),
                         "linear PDM": fixed(pdm_acc),
                         "nearest training example": fixed(nearest_acc)},
            "specificity": {fig4_13.THESIS: per_k(hpdm_spec), fig4_13.CS: per_k(cs_spec),
                            "linear PDM": fixed(pdm_spec),
                            "nearest training example": fixed(1.0)}}


def test_fig4_13_claims_agreeing():
    claims = fig4_13.claims(fig4_13_results(), quick=False)
    assert len(claims) == 7 and set(verdicts(claims)) == {"held"}
    half = find(claims, "about half the constraint surface")
    assert half["measured"] == pytest.approx(0.5)
    assert half["interval"] == pytest.approx([0.5, 0.5])   # the same ratio in every set
    assert find(claims, "a quarter of the linear PDM")["measured"] == pytest.approx(0.25)


def test_fig4_13_claims_contradicting():
    claims = fig4_13.claims(fig4_13_results(hpdm_spec=80.0), quick=False)  # = the CS's
    assert find(claims, "about half")["verdict"] == "not held"
    assert find(claims, "about half")["measured"] == pytest.approx(1.0)
    assert find(claims, "a quarter of")["verdict"] == "not held"
    claims = fig4_13.claims(fig4_13_results(pdm_acc=0.5, hpdm_acc=2.5), quick=False)
    assert find(claims, "linear PDM accuracy error is zero")["verdict"] == "not held"
    assert find(claims, "HPDM accuracy error under 1%")["verdict"] == "not held"
    assert find(claims, "HPDM beats the nearest")["verdict"] == "not held"
    assert find(claims, "constraint surface beats the nearest")["verdict"] == "held"


def test_fig4_13_claims_quick():
    # a --quick run tests the linear PDM's accuracy only, whatever the numbers say
    for results in (fig4_13_results(), fig4_13_results(hpdm_spec=80.0, hpdm_acc=2.5)):
        claims = fig4_13.claims(results, quick=True)
        assert find(claims, "linear PDM accuracy error is zero")["verdict"] == "held"
        others = [c for c in claims if "linear PDM accuracy" not in c["claim"]]
        assert set(verdicts(others)) == {"not tested"}
        assert all(c["note"].startswith(_claims.QUICK) for c in others)


# --- fig3_11 ------------------------------------------------------------------------------

def setting(mean, *, sigma_a=8.0, sigma_n=3.0, e=20, p=32, ci=0.2):
    return {"sigma_a_deg": sigma_a, "sigma_n_px": sigma_n, "n_examples": e, "n_landmarks": p,
            "annotator": {"n_trials": 300, "failure_rate": 0.1, "mean": mean, "ci95": ci,
                          "median": mean}}


def fig3_11_results(*, angle=lambda sa, sn: 10.0 * sn / sa,
                    e_means=(20, 14, 10, 9, 8, 7.9, 7.8, 7.7), p_means=(24, 16, 11, 8)):
    es, ps = (5, 10, 15, 20, 25, 30, 40, 50), (8, 16, 32, 64)
    return {"sweep_a": [setting(angle(sa, sn), sigma_a=sa, sigma_n=sn)
                        for sa in (6.0, 8.0, 12.0, 16.0, 24.0, 32.0)
                        for sn in (0.5, 1.0, 2.0, 3.0, 5.0)],
            "sweep_E": [setting(float(m), e=e) for e, m in zip(es, e_means)],
            "sweep_P": [setting(float(m), p=p) for p, m in zip(ps, p_means)]}


def test_fig3_11_claims_agreeing():
    claims = fig3_11.claims(fig3_11_results(), quick=False)
    assert len(claims) == 5 and set(verdicts(claims)) == {"held"}
    e = find(claims, "number of examples E")
    assert e["measured"] == pytest.approx(7.7 - 20)
    lo, hi = e["interval"]
    assert lo < e["measured"] < hi < 0
    assert find(claims, "above E = 25")["measured"] == pytest.approx(0.3 / 12.3)


def test_fig3_11_claims_contradicting():
    claims = fig3_11.claims(fig3_11_results(
        angle=lambda sa, sn: sa * sn,                  # rises with the angle spread
        e_means=(20, 18, 16, 14, 12, 10, 8, 6),        # no levelling above E = 25
        p_means=(24, 16, 11, 12)), quick=False)        # P = 64 worse than P = 32
    assert find(claims, "angle spread")["verdict"] == "not held"
    assert find(claims, "landmark noise")["verdict"] == "held"
    assert find(claims, "number of examples E")["verdict"] == "held"
    assert find(claims, "above E = 25")["verdict"] == "not held"
    steady = find(claims, "falls steadily")
    assert steady["verdict"] == "not held" and steady["measured"] == pytest.approx(1.0)
    # a setting where no pivot was accepted: the trend through it cannot hold
    results = fig3_11_results()
    del results["sweep_P"][1]["annotator"]["mean"]
    assert find(fig3_11.claims(results, quick=False), "falls steadily")["verdict"] == "not held"


def test_fig3_11_claims_quick():
    for results in (fig3_11_results(), fig3_11_results(angle=lambda sa, sn: sa * sn)):
        assert set(verdicts(fig3_11.claims(results, quick=True))) == {"not tested"}


# --- fig4_14 ------------------------------------------------------------------------------

def fig4_14_results(curve):
    es = [25, 50, 100, 150, 200, 300, 500]
    acc = np.asarray(curve, np.float64)[None, :] * np.array([[0.95], [1.0], [1.05]])
    return {"es": es, "accuracy": acc}


def test_fig4_14_claims():
    agree = fig4_14.claims(fig4_14_results([5.0, 3.0, 1.2, 1.0, 0.9, 0.85, 0.8]), quick=False)
    assert set(verdicts(agree)) == {"held"}
    assert find(agree, "levels out")["measured"] == pytest.approx(0.4 / 3.8)
    # keeps falling past E = 100, over 1% at E = 200
    disagree = fig4_14.claims(fig4_14_results([3.9, 3.0, 2.5, 2.0, 1.5, 1.0, 0.5]),
                              quick=False)
    assert verdicts(disagree) == ["held", "not held", "not held"]
    assert find(disagree, "below 1%")["measured"] == pytest.approx(1.5)
    quick = fig4_14.claims(fig4_14_results([5.0, 3.0, 1.2, 1.0, 0.9, 0.85, 0.8]), quick=True)
    assert set(verdicts(quick)) == {"not tested"}


# --- fig3_8_9: --quick changes no size, so it tests every finding --------------------------

def test_fig3_8_9_claims():
    def results(palm, per, pivots):
        return {"compacter": {"base_set_palm_share": palm},
                "annotator": {"sets_per_finger": per, "pivots": pivots}}

    def pivot(finger, near=True, chained=False):
        return {"finger": finger, "near_finger_base": near, "parented_by_pivot": chained}

    thesis = results(0.9, {"thumb": 2, "index": 1, "middle": 1, "ring": 1, "little": 1},
                     [pivot(f) for f in ("index", "middle", "ring", "little", "thumb")]
                     + [pivot("thumb", chained=True)])
    other = results(0.5, {"thumb": 1, "index": 2, "middle": 1},
                    [pivot("middle"), pivot("ring", near=False)])
    for quick in (False, True):
        assert set(verdicts(fig3_8_9.claims(thesis, quick))) == {"held"}
        assert set(verdicts(fig3_8_9.claims(other, quick))) == {"not held"}
    assert fig3_8_9.claims(other, False)[-1]["measured"] == "no"


# --- table.py -----------------------------------------------------------------------------

DOC = f"# Reproduction\n\nintro\n\n{table.BEGIN}\nold table\n{table.END}\n\nafter\n"


def write(path, payload):
    path.write_text(json.dumps(payload))


def claims_payload(quick=False):
    return {"experiment": "fig4_13", "quick": quick,
            "machine": {"backend": "cpu", "cpu_count": 2, "processor": "x86_64"},
            "claims": [_claims.claim("HPDM specificity at k=20 about half the CS's", "~0.5x",
                                     0.47, held=True, interval=(0.41, 0.53)),
                       _claims.claim("a | b", "< 1%", math.nan, held=False, note="why")]}


def test_table_rows(tmp_path):
    write(tmp_path / "fig4_13.json", claims_payload())
    write(tmp_path / "fig4_14.json", {"experiment": "fig4_14", "quick": True})  # no claims
    rows = table.rows(str(tmp_path))
    assert len(rows) == len(table.CLAIM_SCRIPTS) + 1   # fig4_13's two claims, one row each
    mine = [r for r in rows if r.startswith("| fig4_13 |")]
    assert mine == [
        "| fig4_13 | HPDM specificity at k=20 about half the CS's | ~0.5x | 0.47 [0.41, 0.53] | "
        "held | full, cpu, 2 cores (x86_64) |",
        "| fig4_13 | a \\| b (why) | < 1% | n/a | not held | full, cpu, 2 cores (x86_64) |"]
    assert [r for r in rows if r.startswith("| fig4_14 |")] == [
        "| fig4_14 | (its JSON holds no claims) | | | not run | |"]
    missing = [r for r in rows if r.startswith("| fig3_6 |")]
    assert len(missing) == 1 and "not run" in missing[0] and "no result file" in missing[0]
    write(tmp_path / "fig4_13.json", claims_payload(quick=True))
    assert all("--quick, cpu" in r for r in table.rows(str(tmp_path)) if "fig4_13" in r)


def test_readme_summary_counts_the_verdicts_and_lists_what_failed(tmp_path):
    write(tmp_path / "fig4_13.json", claims_payload())
    text = table.verdicts(str(tmp_path))
    assert text.startswith(table.BEGIN_README) and text.endswith(table.END_README)
    assert "1 hold, 1 do not and 0 were not tested" in text
    assert "- fig4_13 (1 of 2): a \\| b (thesis < 1%; measured n/a)" in text
    assert "HPDM specificity" not in text  # a claim held is counted, not listed
    assert "fig3_6" in text.split("Not held")[0]  # named among the scripts not run


def test_table_splice_and_check(tmp_path):
    results = tmp_path / "results"
    results.mkdir()
    write(results / "fig4_13.json", claims_payload())
    generated = table.table(str(results))
    spliced = table.splice(DOC, generated)
    assert spliced.startswith("# Reproduction\n\nintro\n\n" + table.BEGIN)
    assert spliced.endswith(table.END + "\n\nafter\n") and "old table" not in spliced
    assert table.splice(spliced, generated) == spliced
    with pytest.raises(ValueError, match="markers"):
        table.splice("no markers here", generated)

    doc = tmp_path / "reproduction.md"
    doc.write_text(DOC)
    args = ["--results", str(results), "--doc", str(doc)]
    assert table.main(["--check", *args]) == 1          # stale
    assert doc.read_text() == DOC                       # --check writes nothing
    assert table.main(args) == 0 and doc.read_text() == spliced
    assert table.main(["--check", *args]) == 0          # fresh
    write(results / "fig3_6.json", claims_payload())    # a new result makes it stale again
    assert table.main(["--check", *args]) == 1


def test_the_committed_reproduction_table_is_the_one_the_result_files_give():
    """docs/reproduction.md's generated tables equal what benchmarks/results gives: a hand
    edit, or a result file committed without regenerating them, fails here."""
    assert table.main(["--check"]) == 0
