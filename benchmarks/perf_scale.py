"""Scaling CONDENSATION: throughput against the number of devices and of particles, many
sequences in one call, and memory on a 10,000-frame sequence (the scale issue).

Workload: the Chapter 5 hand set-up (`_hand_tracking`: an HPDM of 20 patches and the Markov
dynamics from rendered training frames; 320x240 test frames of the unseen sequence, 100
landmarks, 21 fitness samples on each normal). Rows:

- devices x particles: ms per frame of `track.run_sharded` (particles split over the first
  n devices; n = 1 is `Condensation.run`), warm (median of 3 runs of the sequence), the
  largest difference of the modal state from the one-device run and how many frames agree
  (to 1e-3) before the first difference. The HPDM's constraint makes discrete choices (which
  patch, inside or on a hyperellipsoid); a particle left exactly on a boundary by the last
  constraint can go either way under a one-ulp difference in a sum that the devices order
  differently, and from then on the two runs differ as runs with different keys do. On a
  CPU the devices are XLA's fake host devices (`--xla_force_host_platform_device_count`,
  which this script sets to 4 when XLA_FLAGS does not say otherwise): they share this
  machine's cores, so they show that sharding works and what it costs, not a speed-up; on
  several GPUs the same call splits the work.
- sequences: frames per second of `track.run_sequences` over S sequences at once.
- memory: a 10,000-frame sequence (the test sequence looped there and back) streamed in
  chunks of 500 frames through `track.run_stream` without storing populations, in a fresh
  process with glibc's mmap threshold fixed (`MALLOC_MMAP_THRESHOLD_`, so freed chunks go
  back to the system): peak resident memory after the first fifth (at least two chunks)
  and at the end,
  beside what storing every population would take.

Usage: python benchmarks/perf_scale.py [--quick] [--json PATH] [--plot PATH]
"""

from __future__ import annotations

import os
import sys

if "xla_force_host_platform_device_count" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "")
                               + " --xla_force_host_platform_device_count=4").strip()

import json  # noqa: E402
import resource  # noqa: E402
import subprocess  # noqa: E402
import time  # noqa: E402

import _common  # noqa: E402
import _hand_tracking as H  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from jaxshape import pipeline, track  # noqa: E402


def sizes(quick: bool) -> dict:
    if quick:
        return {"n_train": 200, "n_test": 12, "particles": [256, 1024], "devices": [1, 4],
                "sequences": [1, 4], "seq_particles": 128, "memory_frames": 2000}
    return {"n_train": 600, "n_test": 40, "particles": [1000, 4000, 16000],
            "devices": [1, 2, 4], "sequences": [1, 4, 16], "seq_particles": 256,
            "memory_frames": 10_000}


def setup(key, sz):
    k_train, k_test = jax.random.split(key)
    tr = H.train(k_train, sz["n_train"])
    hpdm = tr["hpdm"]
    markov = track.MarkovDynamics.fit(hpdm, tr["b_sequences"], pose_sd=pipeline.POSE_SD)
    te = H.test_sequence(k_test, max(sz["n_test"], 80))
    s0 = H.true_states(hpdm, te["silhouettes"])[0]
    return hpdm, markov, jnp.asarray(te["frames"]), s0


def timed(fn, repeats: int = 3):
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn())
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - t0)
    return out, first, float(np.median(times))


def memory_child(n_frames: int, seed: int, n_train: int) -> dict:
    """The memory measurement (run in a fresh process by `memory`)."""
    sz = {"n_train": n_train, "n_test": 80}
    hpdm, markov, frames, s0 = setup(jax.random.key(seed), sz)
    p = 256
    trk = pipeline.make_tracker("markov", hpdm, markov, n_particles=p)
    loop = jnp.concatenate([frames[:80], frames[:80][::-1]])
    chunk = 500
    peaks = []

    def chunks():
        for i in range(n_frames // chunk):
            yield loop[np.arange(i * chunk, (i + 1) * chunk) % len(loop)]
            if i + 1 == max(2, n_frames // chunk // 5):
                peaks.append(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)

    t0 = time.perf_counter()
    res = track.run_stream(trk, jax.random.key(seed), chunks(),
                           pipeline.initial_population(hpdm, s0, p))
    seconds = time.perf_counter() - t0
    peaks.append(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
    d = trk.dim
    stored = n_frames * p * (2 * d + 2) * 4  # s, s_prev, patch, log weight per particle
    return {"frames": int(res.modal_state.shape[0]), "particles": p, "chunk": chunk,
            "peak_mib_after_fifth": peaks[0] / 1024, "peak_mib_end": peaks[-1] / 1024,
            "growth_mib": (peaks[-1] - peaks[0]) / 1024,
            "storing_populations_mib": stored / 2**20,
            "non_finite": int((~np.isfinite(np.asarray(res.modal_state))).sum()),
            "seconds": seconds, "ms_per_frame": 1e3 * seconds / n_frames}


def memory(n_frames: int, seed: int, n_train: int) -> dict:
    env = {**os.environ, "MALLOC_MMAP_THRESHOLD_": "131072"}
    out = subprocess.run([sys.executable, os.path.abspath(__file__), "--memory-child",
                          str(n_frames), str(seed), str(n_train)], capture_output=True,
                         text=True, env=env, timeout=3600)
    if out.returncode != 0:
        raise RuntimeError(f"the memory run failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main():
    if len(sys.argv) > 1 and sys.argv[1] == "--memory-child":
        print(json.dumps(memory_child(*(int(a) for a in sys.argv[2:5]))))
        return
    args = _common.parser(__doc__.splitlines()[0]).parse_args()
    sz = sizes(args.quick)
    t_start = time.perf_counter()
    hpdm, markov, frames, s0 = setup(jax.random.key(args.seed), sz)
    frames = frames[:sz["n_test"]]
    n_dev = jax.device_count()
    rows, grid = [], []
    key = jax.random.key(args.seed + 1)
    for p in sz["particles"]:
        trk = pipeline.make_tracker("markov", hpdm, markov, n_particles=p)
        init = pipeline.initial_population(hpdm, s0, p)
        base = None
        for n in sz["devices"]:
            if n > n_dev:
                continue
            if n == 1:
                fn = lambda trk=trk, init=init: trk.run(key, frames, init)  # noqa: E731
            else:
                mesh = track.particle_mesh(jax.devices()[:n])
                fn = (lambda trk=trk, init=init, mesh=mesh:  # noqa: E731
                      track.run_sharded(trk, key, frames, init, mesh=mesh))
            res, first, warm = timed(fn)
            base = res if base is None else base
            delta = np.max(np.abs(np.asarray(res.modal_state - base.modal_state)), axis=1)
            same = int(np.argmax(delta > 1e-3)) if (delta > 1e-3).any() else len(delta)
            ms = 1e3 * warm / frames.shape[0]
            grid.append({"particles": p, "devices": n, "ms_per_frame": ms,
                         "first_call_s": first, "max_state_difference": float(delta.max()),
                         "frames_equal_before_first_difference": same})
            rows.append([f"{p:,}", n, f"{ms:.1f}", f"{first:.1f}", f"{delta.max():.2g}",
                         f"{same}/{len(delta)}"])
    print(f"{n_dev} devices ({jax.default_backend()}); {frames.shape[0]} frames 320x240, "
          f"HPDM t = {hpdm.n_params}, k = {hpdm.k}")
    print(_common.table(rows, ["particles", "devices", "ms / frame", "first call s",
                               "max |Δ modal state| vs 1 device",
                               "frames equal (1e-3) before the first difference"]))

    seq_rows, seqs = [], []
    p = sz["seq_particles"]
    trk = pipeline.make_tracker("markov", hpdm, markov, n_particles=p)
    init = pipeline.initial_population(hpdm, s0, p)
    for s in sz["sequences"]:
        keys = jax.random.split(jax.random.key(args.seed + 2), s)
        stack = jnp.broadcast_to(frames, (s,) + frames.shape)
        _, first, warm = timed(lambda keys=keys, stack=stack:
                               track.run_sequences(trk, keys, stack, init))
        fps = s * frames.shape[0] / warm
        seqs.append({"sequences": s, "particles": p, "frames_per_s": fps,
                     "first_call_s": first})
        seq_rows.append([s, p, f"{fps:.0f}", f"{first:.1f}"])
    print(_common.table(seq_rows, ["sequences", "particles", "frames / s (all sequences)",
                                   "first call s"]))

    mem = memory(sz["memory_frames"], args.seed, sz["n_train"])
    print(f"memory: {mem['frames']:,} frames, {mem['particles']} particles, chunks of "
          f"{mem['chunk']}: peak {mem['peak_mib_after_fifth']:.0f} MiB after the first fifth, "
          f"{mem['peak_mib_end']:.0f} MiB at the end (+{mem['growth_mib']:.1f} MiB); storing "
          f"the populations would take {mem['storing_populations_mib']:.0f} MiB; "
          f"{mem['non_finite']} non-finite estimates; {mem['ms_per_frame']:.1f} ms / frame")
    one = [g for g in grid if g["devices"] == 1]
    first_diff = min(g["frames_equal_before_first_difference"] for g in grid)
    outcome = (f"outcome: {one[-1]['particles']:,} particles {one[-1]['ms_per_frame']:.1f} "
               f"ms/frame on 1 device; sharded runs equal to it for at least {first_diff} of "
               f"{frames.shape[0]} frames; "
               f"{mem['frames']:,} frames grew peak memory by {mem['growth_mib']:.1f} MiB")
    print(outcome)
    payload = {"params": {**sz, "quick": args.quick, "seed": args.seed}, "grid": grid,
               "sequences": seqs, "memory": mem, "outcome": outcome,
               "seconds_total": time.perf_counter() - t_start}
    _common.write_json(args.json, payload)
    if args.plot:
        plot(args.plot, grid, seqs)


def plot(path, grid, seqs):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for n in sorted({g["devices"] for g in grid}):
        g = [x for x in grid if x["devices"] == n]
        axes[0].loglog([x["particles"] for x in g], [x["ms_per_frame"] for x in g], "o-",
                       label=f"{n} device{'s' if n > 1 else ''}")
    axes[0].set_xlabel("particles")
    axes[0].set_ylabel("ms / frame")
    axes[0].legend(fontsize=8)
    axes[1].semilogx([s["sequences"] for s in seqs], [s["frames_per_s"] for s in seqs], "o-")
    axes[1].set_xlabel("sequences in one call")
    axes[1].set_ylabel("frames / s")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
