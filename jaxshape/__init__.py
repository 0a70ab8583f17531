"""jaxshape: deformable shape models for object tracking, on JAX.

An implementation of T. Heap, *Learning Deformable Shape Models for Object Tracking*
(PhD thesis, University of Leeds, 1998). Subpackages load lazily, so `import jaxshape` (and
the `jaxshape --help` command) stays fast until a subpackage that needs JAX is touched.

- `jaxshape.geometry`: similarity transforms, weighted (generalised) Procrustes alignment,
  contour normals and arc-length resampling.
- `jaxshape.models`: shape models behind one protocol (PDM, polynomial regression PDM, ...).
- `jaxshape.data`: synthetic data sets with ground truth (anglepoise lamps, pivoting arm, ...).
- `jaxshape.eval`: accuracy, specificity and variance-captured measures.
- `jaxshape.image`: rendering, image evidence, the contour fitness, silhouettes, video I/O.
- `jaxshape.fit`: Active Shape Model search and tracking, optimistix refinement.
- `jaxshape.track`: learned dynamics, CONDENSATION, the hybrid tracker.
- `jaxshape.mesh`: simplex meshes, 3D fitting and tracking from 2D views.
- `jaxshape.io`: landmark files (.pts, .asf), the IMM hands, model files.
- `jaxshape.viz`: figures; `jaxshape.pipeline`: the train-and-track steps the command uses.
"""

import importlib as _importlib

__version__ = "0.1.0"

_SUBPACKAGES = ("geometry", "models", "data", "eval", "io", "image", "fit", "track", "mesh",
                "viz", "pipeline")


def __getattr__(name):
    if name in _SUBPACKAGES:
        return _importlib.import_module(f"jaxshape.{name}")
    raise AttributeError(f"module 'jaxshape' has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + list(_SUBPACKAGES))
