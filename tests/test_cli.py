"""The `jaxshape` command: the demo, train / track / evaluate / reproduce, and their
bad-input paths (a message, a non-zero exit code, nothing half-written)."""

import csv
import json
import os
import subprocess
import sys

import jax
import numpy as np
import pytest
from _helpers import all_finite

from jaxshape import cli, data, demo, image, io, models, pipeline, track

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run(args, **kw):
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, cwd=ROOT,
                          timeout=900, **kw)


def fails(capsys, argv, *needles):
    """`argv` exits 1 with a message on stderr holding every needle."""
    assert cli.main(argv) == 1
    err = capsys.readouterr().err
    assert f"jaxshape {argv[0]}: error:" in err, err
    for n in needles:
        assert n in err, err
    return err


@pytest.fixture(scope="module")
def demo_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "out"
    assert cli.main(["demo", "--quick", "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def pts_dir(tmp_path_factory):
    folder = tmp_path_factory.mktemp("pts")
    shapes = np.asarray(data.lamp10(jax.random.key(4), n_examples=40, noise=0.5).shapes)
    for i, s in enumerate(shapes):
        io.write_pts(folder / f"lamp_{i:02d}.pts", s)
    return folder


def test_help_lists_commands_without_importing_jax():
    out = run(["-c", "import sys, jaxshape.cli as c; c.build_parser().print_help(); "
                     "print('JAX' if 'jax' in sys.modules else 'NOJAX')"])
    assert out.returncode == 0, out.stderr
    for command in ("demo", "train", "track", "evaluate", "reproduce"):
        assert command in out.stdout
    assert out.stdout.strip().endswith("NOJAX")
    assert run(["-m", "jaxshape.cli", "--help"]).returncode == 0


def test_the_parser_choices_are_the_library_s():
    assert cli.TRACKERS == pipeline.TRACKERS


def test_no_command_and_bad_arguments_exit_non_zero(capsys, tmp_path):
    assert cli.main([]) == 2
    with pytest.raises(SystemExit) as exc:
        cli.main(["demo", "--seed", "not-a-number"])
    assert exc.value.code != 0 and "invalid int value" in capsys.readouterr().err
    fails(capsys, ["demo", "--seed", "-3", "--out", "unused"], "seed: expected a non-negative")
    (tmp_path / "a_file").write_text("x")
    fails(capsys, ["demo", "--out", str(tmp_path / "a_file")], "out: expected a folder")


def test_demo_quick_writes_every_file(demo_out):
    assert set(demo.FILES) <= set(os.listdir(demo_out))
    assert not [f for f in os.listdir(demo_out) if f.endswith(".tmp")]
    report = json.loads((demo_out / "report.json").read_text())
    assert set(report["trackers"]) == set(pipeline.TRACKERS)
    assert all_finite({k: v for k, v in report.items() if k != "trackers"})
    n = report["sizes"]["n_test"]
    for r in report["trackers"].values():
        assert len(r["fitness"]) == n and np.all(np.isfinite(r["fitness"]))
        assert 0.0 <= r["tracked_fraction"] <= 1.0 and r["seconds"] > 0
        assert r["median_error_px"] is not None and np.isfinite(r["median_error_px"])
    assert report["model_floor_median_px"] >= 0
    md = (demo_out / "report.md").read_text()
    assert all(demo.LABELS[name] in md for name in pipeline.TRACKERS)
    hpdm = io.load(demo_out / "hpdm.npz", expected_type=models.HPDM)
    dyn = io.load(demo_out / "dynamics.npz", expected_type=track.MarkovDynamics)
    assert hpdm.k == report["training"]["patches"] == dyn.transition.shape[0]
    np.testing.assert_allclose(np.asarray(dyn.transition).sum(1), 1.0, atol=1e-5)
    for png in ("shape_space.png", "transition_matrix.png", "tracking.png"):
        assert (demo_out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for video, size in (("test.mp4", (240, 320)), ("tracked.mp4", (480, 640))):
        info = image.video_info(demo_out / video)
        assert info.size == size and info.n_frames == n


def test_track_on_the_demo_video_gives_one_record_per_frame(demo_out, tmp_path):
    out = tmp_path / "tracked"
    assert cli.main(["track", "--model", str(demo_out / "hpdm.npz"), "--dynamics",
                     str(demo_out / "dynamics.npz"), "--video", str(demo_out / "test.mp4"),
                     "--out", str(out), "--particles", "32"]) == 0
    n = image.video_info(demo_out / "test.mp4").n_frames
    payload = json.loads((out / "track.json").read_text())
    assert payload["tracker"] == "markov" and payload["n_frames"] == n
    assert [r["frame"] for r in payload["frames"]] == list(range(n))
    hpdm = io.load(demo_out / "hpdm.npz")
    for r in payload["frames"]:
        assert len(r["b"]) == hpdm.n_params and 0 <= r["patch"] < hpdm.k
        assert r["scale"] > 0 and np.isfinite(r["fitness"])
    rows = list(csv.DictReader((out / "track.csv").read_text().splitlines()))
    assert len(rows) == n and float(rows[3]["fitness"]) == pytest.approx(
        payload["frames"][3]["fitness"], abs=1e-5)
    assert image.video_info(out / "tracked.mp4").n_frames == n


def test_track_with_reseeding_keeps_every_estimate_in_the_frame(demo_out, tmp_path, capsys):
    out = tmp_path / "reseeded"
    args = ["track", "--model", str(demo_out / "hpdm.npz"), "--dynamics",
            str(demo_out / "dynamics.npz"), "--video", str(demo_out / "test.mp4"),
            "--out", str(out), "--particles", "32", "--max-frames", "12"]
    assert cli.main(args + ["--reseed", "0.1", "--confine"]) == 0
    payload = json.loads((out / "track.json").read_text())
    assert payload["reseed"] == 0.1 and payload["confine"] is True
    h, w = image.video_info(demo_out / "test.mp4").size
    assert len(payload["frames"]) == 12
    for r in payload["frames"]:
        assert 0 <= r["tx"] <= w - 1 and 0 <= r["ty"] <= h - 1
    fails(capsys, args + ["--tracker", "asm", "--reseed", "0.1"], "--reseed", "got --tracker asm")


def test_train_from_a_video_and_from_pts_then_evaluate(demo_out, pts_dir, tmp_path):
    model = tmp_path / "hand.npz"
    assert cli.main(["train", "--video", str(demo_out / "test.mp4"), "--out", str(model),
                     "--patches", "3", "--max-frames", "30"]) == 0
    hpdm = io.load(model, expected_type=models.HPDM)
    dyn = io.load(tmp_path / "hand_dynamics.npz", expected_type=track.MarkovDynamics)
    assert hpdm.k == 3 and dyn.dim == hpdm.n_params + 4 and hpdm.n_landmarks == 100
    lamp = tmp_path / "lamp.npz"
    assert cli.main(["train", "--pts", str(pts_dir), "--type", "pdm", "--modes", "4",
                     "--out", str(lamp)]) == 0
    pdm = io.load(lamp, expected_type=models.PDM)
    assert pdm.n_params == 4 and not (tmp_path / "lamp_dynamics.npz").exists()
    result = tmp_path / "eval.json"
    assert cli.main(["evaluate", "--model", str(lamp), "--pts", str(pts_dir), "--samples",
                     "200", "--json", str(result)]) == 0
    r = json.loads(result.read_text())
    # the same numbers as the library's, on the same shapes
    shapes = np.stack([io.read_pts(p) for p in sorted(pts_dir.glob("*.pts"))])
    from jaxshape import eval

    assert r["n_shapes"] == 40
    assert r["accuracy_percent"] == pytest.approx(float(eval.accuracy(pdm, shapes).percent))
    assert r["specificity_error"] > 0


def test_bad_inputs_exit_with_a_message_and_write_nothing(capsys, demo_out, pts_dir,
                                                          tmp_path):
    m, d, v = (str(demo_out / f) for f in ("hpdm.npz", "dynamics.npz", "test.mp4"))
    out = tmp_path / "o.npz"
    fails(capsys, ["train", "--video", str(tmp_path / "missing.mp4"), "--out", str(out)],
          "--video", "does not exist")
    fails(capsys, ["train", "--video", v, "--pts", str(pts_dir), "--out", str(out)],
          "exactly one of --video, --images or --pts")
    fails(capsys, ["train", "--pts", str(tmp_path), "--out", str(out)], "no .pts files")
    fails(capsys, ["train", "--pts", str(pts_dir), "--out", str(tmp_path / "no" / "m.npz")],
          "--out", "does not exist")
    fails(capsys, ["train", "--pts", str(pts_dir), "--patches", "99", "--out", str(out)],
          "--patches")
    bad = tmp_path / "bad.pts"
    bad.write_text("version: 1\nn_points: 3\n{\n1 2\n}\n")
    (tmp_path / "badpts").mkdir()
    os.replace(bad, tmp_path / "badpts" / "bad.pts")
    fails(capsys, ["train", "--pts", str(tmp_path / "badpts"), "--out", str(out)], "bad.pts")
    assert not out.exists()

    junk = tmp_path / "junk.npz"
    junk.write_bytes(os.urandom(300))
    track_out = tmp_path / "t"
    fails(capsys, ["track", "--model", str(junk), "--video", v, "--out", str(track_out)],
          "--model")
    fails(capsys, ["track", "--model", d, "--video", v, "--out", str(track_out)], "--model")
    fails(capsys, ["track", "--model", m, "--video", v, "--out", str(track_out),
                   "--tracker", "hybrid"], "--dynamics", "Markov dynamics")
    fails(capsys, ["track", "--model", m, "--dynamics", d, "--video", str(tmp_path),
                   "--out", str(track_out)], "--video")
    fails(capsys, ["track", "--model", m, "--video", v, "--out", str(track_out),
                   "--init-pose", "1,2,zero,0"], "--init-pose")
    fails(capsys, ["track", "--model", m, "--video", v, "--out", str(track_out),
                   "--particles", "0"], "--particles")
    assert not track_out.exists() or not os.listdir(track_out)

    fails(capsys, ["evaluate", "--model", m, "--pts", str(pts_dir)], "landmarks")
    fails(capsys, ["reproduce", "fig9_9"], "unknown experiment", "fig5_5", "table3_1")


def test_reproduce_runs_the_benchmark_and_says_where_its_files_went(tmp_path, capsys):
    assert cli.main(["reproduce", "table3_1", "--quick", "--out", str(tmp_path)]) == 0
    said = capsys.readouterr().out
    j, p = tmp_path / "table3_1.json", tmp_path / "table3_1.png"
    assert str(j) in said and str(p) in said
    result = json.loads(j.read_text())
    assert all_finite(result) and result["params"]["quick"] is True
    assert p.read_bytes()[:4] == b"\x89PNG"
    assert np.isclose(result["results"]["Standard PDM"]["batch_ratio"], 1.0)
    assert all(r["batch_ratio"] > 0 for r in result["results"].values())


def test_fig3_6_quick_writes_json_and_plot(tmp_path):
    j, p = tmp_path / "out.json", tmp_path / "out.png"
    out = run([os.path.join("benchmarks", "fig3_6.py"), "--quick", "--json", str(j), "--plot",
               str(p)])
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-2].startswith("outcome:")
    result = json.loads(j.read_text())
    assert all_finite(result) and result["params"]["quick"] is True
    assert p.read_bytes()[:4] == b"\x89PNG"
    for curve in result["mean"].values():
        assert np.isclose(curve[-1], 1.0, atol=0.01) or curve[-1] <= 1.0 + 1e-6
        assert np.all(np.diff(curve) >= -1e-9)
