"""Beyond one sequence, one device, one process: many sequences in one call, sweeps as one
batched computation, particles sharded over (fake CPU) devices, a sweep split over two
jax.distributed processes on loopback, and a 10,000-frame run in bounded memory."""

import json
import os
import socket
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _helpers import subprocess_env
from _scale_scene import SETTINGS, frames, init, sweep_fn, sweep_keys, tracker

from jaxshape import track

HERE = os.path.dirname(os.path.abspath(__file__))

# The comparisons below are between separately compiled programs (a vmap or lax.map over
# sequences, a sweep, particles sharded over devices, another process), which may round the
# fitness differently; they allow that rounding. They also need every resampling and modal
# choice to come out the same in both, which holds while no resampling pointer lies within
# that rounding of a boundary of the cumulative weights (with 32 particles over 5 frames the
# nearest is far from one). A difference of whole pixels in a state would be such a flipped
# choice, not a tracking error.


@pytest.fixture(scope="module")
def scene():
    trk = tracker()
    f = frames(5)
    return {"tracker": trk, "frames": f, "init": init(trk),
            "seqs": jnp.stack([f, jnp.clip(f * 0.9 + 0.05, 0, 1), f[::-1]])}


def test_many_sequences_in_one_call_equal_each_run(scene):
    trk, seqs = scene["tracker"], scene["seqs"]
    keys = jax.random.split(jax.random.key(9), 3)
    many = track.run_sequences(trk, keys, seqs, scene["init"])
    assert many.modal_state.shape == (3, 5, trk.dim) and many.particles.s.shape[:2] == (3, 32)
    for i in range(3):
        one = trk.run(keys[i], seqs[i], scene["init"])
        np.testing.assert_allclose(many.modal_state[i], one.modal_state, atol=1e-4)
        np.testing.assert_allclose(many.modal_fitness[i], one.modal_fitness, atol=1e-5)
    # in batches of two (lax.map): the same numbers; per-sequence populations work too
    batched = track.run_sequences(trk, keys, seqs, scene["init"], batch_size=2)
    np.testing.assert_allclose(batched.mean_state, many.mean_state, atol=1e-4)
    pops = jax.tree.map(lambda x: jnp.stack([x] * 3), scene["init"])
    np.testing.assert_allclose(track.run_sequences(trk, keys, seqs, pops).modal_state,
                               many.modal_state, atol=1e-4)


def test_run_sequences_rejects_bad_input(scene):
    trk, seqs = scene["tracker"], scene["seqs"]
    keys = jax.random.split(jax.random.key(9), 3)
    with pytest.raises(ValueError, match="keys: expected a batch of jax.random keys"):
        track.run_sequences(trk, np.zeros(3), seqs, scene["init"])
    with pytest.raises(ValueError, match=r"frames: expected \(S, T, H, W\) with S = 3"):
        track.run_sequences(trk, keys, seqs[:2], scene["init"])
    with pytest.raises(ValueError, match="init: expected populations with a leading axis"):
        bad = jax.tree.map(lambda x: jnp.stack([x] * 2), scene["init"])
        track.run_sequences(trk, keys, seqs, bad)
    with pytest.raises(ValueError, match="batch_size"):
        track.sweep(sweep_fn, keys, SETTINGS, batch_size=0)


def test_a_sweep_is_every_setting_times_every_trial():
    # the two-process test's grid (3 settings x 5 trials): its one-process run reuses this
    # compilation
    keys = sweep_keys()
    grid = track.sweep(sweep_fn, keys, SETTINGS)
    assert grid["fitness"].shape == (3, 5) and grid["xy"].shape == (3, 5, 2)
    one_trial = jax.jit(sweep_fn)
    for m in range(3):
        for r in range(5):
            one = one_trial(keys[r], SETTINGS[m])
            np.testing.assert_allclose(grid["fitness"][m, r], one["fitness"], atol=1e-5)
            np.testing.assert_allclose(grid["xy"][m, r], one["xy"], atol=1e-3)
    chunked = track.sweep(sweep_fn, keys, SETTINGS, batch_size=4)
    np.testing.assert_allclose(chunked["xy"], grid["xy"], atol=1e-3)
    with pytest.raises(ValueError, match="same leading axis"):
        track.sweep(sweep_fn, keys, {"a": jnp.zeros(2), "b": jnp.zeros(3)})


def test_sharded_particles_give_the_single_device_result(scene):
    assert jax.device_count() >= 4, "conftest fakes 4 CPU devices"
    trk, f, pop = scene["tracker"], scene["frames"], scene["init"]
    key = jax.random.key(5)
    one = trk.run(key, f, pop)
    mesh = track.particle_mesh(jax.devices()[:4])
    sharded = track.run_sharded(trk, key, f, pop, mesh=mesh)
    np.testing.assert_allclose(sharded.modal_state, one.modal_state, atol=1e-4)
    np.testing.assert_allclose(sharded.mean_state, one.mean_state, atol=1e-3)
    np.testing.assert_allclose(sharded.ess, one.ess, rtol=1e-4)
    # the population stays split over the four devices
    spec = sharded.particles.s.sharding
    assert len(spec.device_set) == 4 and spec.spec[0] == "particles"
    with pytest.raises(ValueError, match="cannot be split evenly over 3 devices"):
        track.shard_particles(pop, track.particle_mesh(jax.devices()[:3]))


def test_process_share_covers_every_trial_once():
    for n in (1, 5, 8, 13):
        for count in (1, 2, 3):
            idx = np.concatenate([np.arange(n)[track.process_share(n, i, count)]
                                  for i in range(count)])
            assert idx.tolist() == list(range(n))
    with pytest.raises(ValueError, match="index"):
        track.process_share(4, 2, 2)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_two_process_sweep_returns_the_one_process_numbers(tmp_path):
    out = tmp_path / "grid.npz"
    port = _free_port()
    env = subprocess_env(device_count=1)  # the same compile options as the one-process run
    script = os.path.join(HERE, "_two_process_sweep.py")
    procs = [subprocess.Popen([sys.executable, script, str(rank), str(port), str(out)],
                              cwd=HERE, env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for rank in (0, 1)]
    logs = [p.communicate(timeout=600) for p in procs]
    for p, (_, err) in zip(procs, logs):
        assert p.returncode == 0, err[-3000:]
    got = np.load(out)
    assert int(got["processes"]) == 2 and got["share"].tolist() == [0, 3]
    want = track.sweep(sweep_fn, sweep_keys(), SETTINGS)
    assert got["fitness"].shape == (3, 5)
    np.testing.assert_allclose(got["fitness"], want["fitness"], atol=1e-5)
    np.testing.assert_allclose(got["xy"], want["xy"], atol=1e-3)


def test_ten_thousand_frames_in_bounded_memory():
    """10,000 frames streamed in chunks of 500 with 256 particles: no NaN, the estimate
    stays on the object, and the peak memory grows by less than 16 MiB from the first
    2,000 frames to the end (storing the populations would take ~140 MiB). glibc's
    adaptive mmap threshold lets freed frame chunks fragment the heap (resident memory
    then creeps up by about half a chunk per chunk with nothing held), so the run fixes the
    threshold: what is measured is what the program keeps."""
    # Its time goes to running 10,000 frames, not compiling: XLA's default optimisation.
    env = subprocess_env(optimised=True, MALLOC_MMAP_THRESHOLD_="131072")
    out = subprocess.run([sys.executable, os.path.join(HERE, "_long_run.py"), "10000", "500",
                          "256"], cwd=HERE, capture_output=True, text=True, timeout=900,
                         env=env)
    assert out.returncode == 0, out.stderr[-3000:]
    r = json.loads(out.stdout.strip().splitlines()[-1])
    assert r["frames"] == 10_000 and r["non_finite"] == 0
    assert r["xy_min"][0] > 5 and r["xy_max"][0] < 59 and r["xy_min"][1] > 5
    assert r["mean_fitness_last_1000"] > 0.3
    assert (r["peak_kib_end"] - r["peak_kib_early"]) / 1024 < 16
