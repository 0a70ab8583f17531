"""Names the command line offers and the library accepts, in a module that imports nothing, so
the parser (`jaxshape.cli`) can list them without loading JAX."""

ENTRIES = ("bottom", "top", "left", "right", "none")
"""The image edge a tracked object enters from (`none`: its whole outline, a closed contour)."""

TRACKERS = ("asm", "fokker-planck", "markov", "hybrid")
"""The trackers of the pipeline (`jaxshape.pipeline.run_tracker`) and of `jaxshape track`."""
