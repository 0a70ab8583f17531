"""One process of the two-process sweep test: `python _two_process_sweep.py RANK PORT OUT`.

Both processes join a jax.distributed job with a coordinator on 127.0.0.1:PORT, run their
share of `_scale_scene`'s sweep, and gather the whole grid; process 0 writes it to OUT
(.npz)."""

import sys

if __name__ == "__main__":
    rank, port, out = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
    from jaxshape import track

    track.initialize_distributed(f"127.0.0.1:{port}", 2, rank)
    import jax
    import numpy as np
    from _scale_scene import SETTINGS, sweep_fn, sweep_keys

    result = track.sweep_across_processes(sweep_fn, sweep_keys(), SETTINGS)
    share = track.process_share(5)
    if rank == 0:
        np.savez(out + ".tmp.npz", fitness=np.asarray(result["fitness"]),
                 xy=np.asarray(result["xy"]), processes=jax.process_count(),
                 share=[share.start, share.stop])
        import os

        os.replace(out + ".tmp.npz", out)
    jax.distributed.shutdown()
