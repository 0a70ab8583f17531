"""The Chapter 5 benchmarks compute their verdicts from their numbers: fake results that
agree with the thesis give "held", results that contradict it "not held", and a run too
small to test a claim (a `--quick` run, or fewer than 10 keys / 20 changes) "not tested".
The claims functions are pure, so no tracker runs here."""

import os
import sys

import numpy as np
import pytest

BENCHMARKS = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "benchmarks"))


@pytest.fixture(scope="module")
def bench():
    sys.path.insert(0, BENCHMARKS)
    try:
        import fig5_5
        import fig5_6
        import fig5_8
        import jump_sweep
    finally:
        sys.path.remove(BENCHMARKS)
    return fig5_5, fig5_6, fig5_8, jump_sweep


def _tracker(recovery, between, recovered, ms=1.0, n=24):
    rng = np.random.default_rng(0)
    return {"recovery_frames": list(recovery + rng.uniform(-0.5, 0.5, n)),
            "recovered": [recovered] * n,
            "error_after_px": list(2 + rng.uniform(0, 1, n)),
            "error_between_px": list(between + rng.uniform(-0.05, 0.05, n)),
            "tracked_fraction": [0.7] * 10, "ms_per_frame": [ms] * 10}


def _pool(markov_frames, fp_frames, markov_between=1.5, fp_between=1.5, markov_ms=1.0):
    return {"ASM": _tracker(25.0, 6.0, False),
            "Fokker-Planck": _tracker(fp_frames, fp_between, True),
            "Markov": _tracker(markov_frames, markov_between, True, ms=markov_ms),
            "hybrid Fokker-Planck": _tracker(fp_frames, fp_between, True),
            "hybrid Markov": _tracker(markov_frames, markov_between, True),
            "Markov + jump pose": _tracker(markov_frames, markov_between, True),
            "_jumps": [1.0] * 24}


def _verdicts(claims):
    return {c["claim"]: c["verdict"] for c in claims}


def test_fig5_5_verdicts_follow_the_numbers(bench):
    fig5_5 = bench[0]
    agree = _verdicts(fig5_5.claims(_pool(4.0, 12.0), n_keys=10, quick=False))
    assert set(agree.values()) == {"held"}, agree
    # Markov slower to recover and less precise: the two claims about it are not held
    worse = fig5_5.claims(_pool(14.0, 6.0, markov_between=2.5, markov_ms=2.0), 10, False)
    v = _verdicts(worse)
    slower = [k for k in v if k.startswith("Markov (eq 5.4) recovers")]
    precise = [k for k in v if k.startswith("Markov (eq 5.4) as precise")]
    assert v[slower[0]] == "not held" and v[precise[0]] == "not held"
    assert v[[k for k in v if k.startswith("Markov costs")][0]] == "not held"
    # too few keys, or --quick: nothing is judged
    for n_keys, quick in ((3, False), (10, True)):
        small = fig5_5.claims(_pool(4.0, 12.0), n_keys, quick)
        assert {c["verdict"] for c in small[:-1]} == {"not tested"}
    assert fig5_5.claims(_pool(4.0, 12.0), 10, True)[-1]["verdict"] == "not tested"
    # every record has the form the reproduction table reads
    for c in worse:
        assert set(c) == {"claim", "thesis", "measured", "interval", "verdict", "note"}


def _course(frames, p20):
    return {"frames_to_cluster": frames, "progress_after_20": p20, "progress_after_10": p20,
            "formed": True}


def test_fig5_6_verdicts_follow_the_numbers(bench):
    fig5_6 = bench[1]
    rng = np.random.default_rng(1)
    good = {"Markov": [_course(8 + rng.uniform(-1, 1), 0.9) for _ in range(25)],
            "Fokker-Planck": [_course(24 + rng.uniform(-1, 1), 0.5) for _ in range(25)]}
    assert {c["verdict"] for c in fig5_6.claims(good, 10, False)} == {"held"}
    bad = {"Markov": [_course(24 + rng.uniform(-1, 1), 0.2) for _ in range(25)],
           "Fokker-Planck": [_course(8 + rng.uniform(-1, 1), 0.95) for _ in range(25)]}
    assert {c["verdict"] for c in fig5_6.claims(bad, 10, False)} == {"not held"}
    assert {c["verdict"] for c in fig5_6.claims(good, 10, True)} == {"not tested"}


def _speed(hybrid_failed, cond_failed, hybrid_ms, cond_ms, hybrid_episodes, reinit):
    return {"hybrid": {"failed_frames": hybrid_failed, "ms_per_frame": hybrid_ms,
                       "failure_episodes": hybrid_episodes},
            "CONDENSATION": {"failed_frames": cond_failed, "ms_per_frame": cond_ms,
                             "failure_episodes": 3},
            "ASM + re-init": {"n_frames": 60, "reinitialisations": reinit,
                              "failure_episodes": 4}}


def test_fig5_8_verdicts_follow_the_numbers(bench):
    fig5_8 = bench[2]
    good = {"moderate": _speed(10, 50, 2.0, 4.0, 0, 0), "8x": _speed(5, 20, 2.0, 4.0, 1, 12)}
    assert {c["verdict"] for c in fig5_8.claims(good, False)} == {"held"}
    # the hybrid 11x CONDENSATION's time, failing more, in six episodes at 8x; ASM rarely
    # re-initialised
    bad = {"moderate": _speed(60, 50, 44.0, 4.0, 0, 0), "8x": _speed(30, 20, 44.0, 4.0, 6, 2)}
    assert {c["verdict"] for c in fig5_8.claims(bad, False)} == {"not held"}
    assert {c["verdict"] for c in fig5_8.claims(good, True)} == {"not tested"}


def test_jump_sweep_verdicts_follow_the_numbers(bench):
    """One claim per change size and Markov variant; Markov faster at the full change and
    slower at a small one gives "held" there and "not held" here."""
    jump_sweep = bench[3]

    def size(markov, fp):
        return {"jumps": [0.5] * 24, "trackers": {
            "Fokker-Planck": _tracker(fp, 1.5, True), "Markov": _tracker(markov, 1.5, True),
            "Markov + jump pose": _tracker(markov, 1.5, True)}}

    pool = {0.25: size(9.0, 3.0), 1.0: size(3.0, 11.0)}
    v = [c["verdict"] for c in jump_sweep.claims(pool, 10, False)]
    assert v == ["not held", "not held", "held", "held"]
    assert {c["verdict"] for c in jump_sweep.claims(pool, 3, False)} == {"not tested"}
    assert {c["verdict"] for c in jump_sweep.claims(pool, 10, True)} == {"not tested"}
