"""The 10,000-frame run of the memory test: `python _long_run.py N_FRAMES CHUNK P`.

Streams N_FRAMES frames (the rendered moving ellipse, looping back and forth) through
`track.run_stream` in chunks, recording the process's peak resident memory after the first
fifth and at the end; prints one JSON line."""

import json
import resource
import sys

if __name__ == "__main__":
    n, chunk, p = (int(a) for a in sys.argv[1:4])
    import jax
    import jax.numpy as jnp
    import numpy as np
    from _scale_scene import frames, init, tracker

    from jaxshape import track

    loop = frames(40, start=(16.0, 20.0), step=(0.8, 0.2))
    loop = jnp.concatenate([loop, loop[::-1]])  # there and back: 80 frames
    trk = tracker(p)
    peaks = []

    def chunks():
        for i in range(n // chunk):
            idx = (np.arange(i * chunk, (i + 1) * chunk) % len(loop))
            yield loop[idx]
            if i + 1 == max(2, n // chunk // 5):
                peaks.append(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)

    res = track.run_stream(trk, jax.random.key(0), chunks(), init(trk, centre=(16.0, 20.0)))
    peaks.append(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
    xy = np.asarray(res.modal_state[:, :2])
    print(json.dumps({"frames": int(res.modal_state.shape[0]),
                      "peak_kib_early": peaks[0], "peak_kib_end": peaks[-1],
                      "non_finite": int((~np.isfinite(np.asarray(res.modal_state))).sum()),
                      "xy_min": xy.min(0).tolist(), "xy_max": xy.max(0).tolist(),
                      "mean_fitness_last_1000": float(np.mean(res.modal_fitness[-1000:]))}))
