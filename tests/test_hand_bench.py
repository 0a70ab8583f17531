"""The automatic-hand reproduction scripts (Figs 4.2 and 4.24) in quick mode: each prints a
table ending in an outcome line per claim, writes finite JSON holding those claims, and
PNGs."""


import numpy as np
from _helpers import PNG, run_quick


def test_fig4_2_quick(tmp_path):
    result, _ = run_quick("fig4_2.py", tmp_path)
    assert all(c["verdict"] != "not tested" for c in result["claims"])
    assert set(result["held"]) == {"hollow_triangle", "non_planar", "mean_shape_invalid"}
    n = result["params"]["n_frames"]
    assert result["status_counts"]["ok"] == result["n_shapes"] <= n
    assert sum(result["status_counts"].values()) == n
    tri = result["triangle"]
    assert np.asarray(tri["vertices"]).shape == (3, 3)
    assert tri["inradius"] > 0 and tri["hollow_ratio"] >= 0 and tri["bend_ratio"] > 0
    assert 0 < tri["max_angular_gap_deg"] <= 360
    share = result["variance_share_first3"]
    assert all(0 < s < 1 for s in share) and share == sorted(share, reverse=True)
    assert result["mean_shape"]["mean_to_nearest"] > 0
    assert len(result["b_first3"]) == len(result["labels"]) == result["n_shapes"]
    assert set(result["labels"]) <= {"flat", "fist", "point"}


def test_fig4_24_quick(tmp_path):
    result, p = run_quick("fig4_24.py", tmp_path)
    assert {c["verdict"] for c in result["claims"]} == {"not tested"}
    assert set(result["held"]) == {"far_better_than_pdm", "little_gain_20_to_80",
                                   "hpdm_shapes_hand_like"}
    ks = result["params"]["ks"]
    assert len(ks) >= 2 and result["params"]["n_drawn_modes"] >= 2
    spec, acc = result["specificity"], result["accuracy_percent"]
    assert len(spec["hpdm"]) == len(ks) == len(acc["hpdm"])
    # the held-out shapes are valid: a model moves them a little, by a percent or so
    assert all(0 < a < 10 for a in acc["hpdm"]) and 0 < acc["linear_pdm"] < 10
    assert all(s > 0 for s in spec["hpdm"]) and spec["linear_pdm"] > 0
    assert 0 < spec["floor"] < spec["linear_pdm"]
    np.testing.assert_allclose(result["ratio_hpdm_to_pdm"],
                               np.asarray(spec["hpdm"]) / spec["linear_pdm"])
    assert result["n_train_shapes"] == result["status_counts"]["train"]["ok"] > 0
    drawn = result["drawn"]
    assert len(drawn["pdm_worst5_distance"]) == len(drawn["hpdm_worst5_distance"]) == 5
    # worst first, as eval.maximally_non_valid orders them
    assert drawn["pdm_worst5_distance"] == sorted(drawn["pdm_worst5_distance"], reverse=True)
    for extra in ("_traversals.png", "_nonvalid.png"):
        assert (tmp_path / f"out{extra}").read_bytes()[:8] == PNG
