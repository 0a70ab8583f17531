"""jaxshape: deformable shape models for object tracking, on JAX.

An implementation of T. Heap, *Learning Deformable Shape Models for Object Tracking*
(PhD thesis, University of Leeds, 1998). Subpackages load lazily, so `import jaxshape` (and
the `jaxshape --help` command) stays fast until a subpackage that needs JAX is touched.

- `jaxshape.geometry`: similarity transforms, weighted (generalised) Procrustes alignment,
  contour normals and arc-length resampling.
- `jaxshape.models`: shape models behind one protocol (PDM, polynomial regression PDM, ...).
- `jaxshape.data`: synthetic data sets with ground truth (anglepoise lamps, pivoting arm, ...).
- `jaxshape.eval`: accuracy, specificity and variance-captured measures.
- `jaxshape.io`: landmark files (.pts, .asf), the IMM hands, model files.
"""

import importlib as _importlib

__version__ = "0.1.0"

_SUBPACKAGES = ("geometry", "models", "data", "eval", "io", "image", "fit", "track", "mesh", "viz")


def __getattr__(name):
    if name in _SUBPACKAGES:
        return _importlib.import_module(f"jaxshape.{name}")
    raise AttributeError(f"module 'jaxshape' has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + list(_SUBPACKAGES))
