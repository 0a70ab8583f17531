r"""The measurement along contour normals, in one object: how a frame is prepared, how the
profiles along the normals are sampled, how the strongest edge on each is found and how a
contour's fitness is scored (Heap 1998, §2.2.3, §2.2.4, §5.4 footnote 2, §6.3.1).

The ASM (`jaxshape.fit.asm`), CONDENSATION (`jaxshape.track.Condensation`), the hybrid
tracker's ASM refinement, gradient refinement (`jaxshape.fit.refine`) and the 3D tracker
(`jaxshape.mesh.track3d`) all take a `ContourMeasure`, so a tracker and its refiner measure
a frame the same way by construction: there is one place each setting is declared.

A frame is prepared once (`ContourMeasure.prepare`): a Gaussian pyramid, each level smoothed
by `smooth` px, its grey levels (for the profiles) and its edge strengths
`min(|∇I| / full_strength, 1)` (for the fitness) packed for bilinear sampling with the margin
the profiles need (`PreparedImage`). Everything else is a pure method of arrays.
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._validation import (
    ArrayIn,
    as_float_array,
    check_finite,
    check_positive_float,
    check_positive_int,
    is_tracer,
)
from ..geometry import contour_normals
from ..geometry.internal import check_parts
from ._evidence import EdgeEvidence, _edge_image, _gaussian_taps, _smooth_axis
from ._evidence import edges_from_profiles as _edges_from_profiles
from ._fitness import compiled_fitness
from ._peaks import check_polarity
from ._profiles import PackedImage, _pack, check_image, half_length, margin_for, profiles_along
from ._pyramid import pyramid_levels

_MIN_MARGIN = 24


class PreparedImage(eqx.Module):
    """A frame prepared for measurement (`ContourMeasure.prepare`): at every pyramid level,
    finest first, the smoothed grey levels (for the profiles; empty when prepared with
    `grey=False`) and the edge-strength image (for the fitness), each a `PackedImage`."""

    grey: tuple[PackedImage, ...]
    edges: tuple[PackedImage, ...]

    @property
    def levels(self) -> int:
        """The number of pyramid levels."""
        return len(self.edges)

    @property
    def height(self) -> int:
        """The full-resolution frame's height in pixels."""
        return self.edges[0].height

    @property
    def width(self) -> int:
        """The full-resolution frame's width in pixels."""
        return self.edges[0].width


def _smooth(image, sigma: float):
    if sigma <= 0:
        return image
    taps = _gaussian_taps(sigma)
    return _smooth_axis(_smooth_axis(image, taps, 0), taps, 1)


class ContourMeasure(eqx.Module):
    """Every setting of the measurement along a contour's normals (module docstring). All
    fields are static (hashable), so a measure is a pytree without leaves: pass it to `jit`ed
    functions as an ordinary argument, one compilation per distinct measure.

    **Fields:**
    - `n_samples` (21): `K` samples per normal, odd (so the landmark itself is sampled), >= 3.
    - `spacing` (1.0): px between samples; a profile reaches `L = (K-1)/2 * spacing` px
      either side of its landmark (at the pyramid level searched).
    - `closed` (True), `parts` (None): the contour's structure, for the normals
      (`jaxshape.geometry.contour_normals`): closed or open, or `(start, stop)` landmark
      ranges each a contour of its own.
    - `sigma` (None: `L / 2`): the fitness's proximity weight, px (`jaxshape.image.fitness`).
    - `smooth` (1.0): the Gaussian smoothing of each pyramid level before profiles and edge
      strengths, px (0: none).
    - `full_strength` (0.25): the gradient magnitude that counts as a full-strength edge in
      the edge-strength image (`jaxshape.image.edge_image`).
    - `polarity` (0): the sign of the intensity change the strongest-edge search looks for
      along the normal: 0 either, +1 rising, -1 falling (`jaxshape.image.strongest_edges`).
    - `min_strength` (0.0): the intensity change an edge must exceed to count as evidence.
    """

    n_samples: int = eqx.field(static=True)
    spacing: float = eqx.field(static=True)
    closed: bool = eqx.field(static=True)
    parts: tuple[tuple[int, int], ...] | None = eqx.field(static=True)
    sigma: float = eqx.field(static=True)
    smooth: float = eqx.field(static=True)
    full_strength: float = eqx.field(static=True)
    polarity: int = eqx.field(static=True)
    min_strength: float = eqx.field(static=True)

    def __init__(self, n_samples: int = 21, spacing: float = 1.0, *, closed: bool = True,
                 parts=None, sigma: float | None = None, smooth: float = 1.0,
                 full_strength: float = 0.25, polarity: int = 0, min_strength: float = 0.0):
        n = check_positive_int(n_samples, "n_samples", minimum=3)
        if n % 2 == 0:
            raise ValueError(f"n_samples: expected an odd number (so that the landmark itself "
                             f"is sampled), got {n}")
        self.n_samples = n
        self.spacing = check_positive_float(spacing, "spacing")
        self.closed = bool(closed)
        if parts is not None:
            try:
                parts = tuple((int(a), int(b)) for a, b in parts)
            except (TypeError, ValueError):
                raise ValueError(f"parts: expected (start, stop) landmark ranges, got "
                                 f"{parts!r}") from None
        self.parts = parts
        self.sigma = (half_length(n, self.spacing) / 2 if sigma is None
                      else check_positive_float(sigma, "sigma"))
        self.smooth = check_positive_float(smooth, "smooth", allow_zero=True)
        self.full_strength = check_positive_float(full_strength, "full_strength")
        self.polarity = check_polarity(polarity)
        self.min_strength = check_positive_float(min_strength, "min_strength", allow_zero=True)

    # ---- derived settings -----------------------------------------------------------------

    @property
    def half_length(self) -> float:
        """`L = (K - 1) / 2 * spacing`, how far a profile reaches either side of its landmark."""
        return half_length(self.n_samples, self.spacing)

    @property
    def margin(self) -> int:
        """The packing margin of a prepared frame: enough that no profile sample of a landmark
        within the image needs clamping (at least 24 px)."""
        return max(_MIN_MARGIN, margin_for(self.n_samples, self.spacing))

    def check_landmarks(self, n_landmarks: int, name: str = "model") -> None:
        """Raise a `ValueError` naming `name` unless a contour of `n_landmarks` landmarks can be
        measured: at least 3 for a closed contour (2 open), and `parts` within range."""
        if self.parts is not None:
            check_parts(self.parts, n_landmarks)
        elif n_landmarks < (3 if self.closed else 2):
            raise ValueError(f"{name}: expected at least {3 if self.closed else 2} landmarks "
                             f"for a contour, got {n_landmarks}")

    # ---- pure measurement -----------------------------------------------------------------

    def prepare(self, image: ArrayIn, levels: int = 1, *, grey: bool = True) -> PreparedImage:
        """A frame prepared for measurement: a `levels`-level Gaussian pyramid (finest first),
        each level smoothed by `smooth` px, its grey levels and edge strengths packed with
        `margin` px of replicated border. `grey=False` leaves the grey levels out, for
        callers that only score the fitness (which reads the edge strengths alone).

        Pure and traceable inside compiled code (`levels`, `grey` static); called with a
        concrete array, it checks `image` (`(H, W)`, finite; uint8 is divided by 255) and runs
        compiled. Prepare once, measure many times."""
        levels = check_positive_int(levels, "levels")
        if is_tracer(image):
            return self._prepare(image, levels, bool(grey))
        if getattr(image, "dtype", None) == np.uint8:
            image = np.asarray(image, np.float32) / 255.0
        image = check_image(image)
        if isinstance(image, PackedImage):
            raise ValueError("image: expected a plain (H, W) grey image, not a PackedImage")
        return _prepare_jit(self, jnp.asarray(image), levels, bool(grey))

    def _prepare(self, image, levels: int, grey: bool) -> PreparedImage:
        if image.dtype == jnp.uint8:
            image = image.astype(jnp.float32) / 255.0
        image = image.astype(jnp.float32)
        greys, edges = [], []
        for level in pyramid_levels(image, levels):
            smooth = _smooth(level, self.smooth)
            if grey:
                greys.append(_pack(smooth, self.margin))
            edges.append(_pack(_edge_image(smooth, jnp.float32(self.full_strength), sigma=0.0),
                               self.margin))
        return PreparedImage(tuple(greys), tuple(edges))

    def normals(self, shape: ArrayIn) -> Float[Array, "*B N 2"]:
        """The unit normals of a contour `(N, 2)` (or `(..., N, 2)`), outward for a
        counter-clockwise one (`jaxshape.geometry.contour_normals` with `closed`, `parts`)."""
        return contour_normals(shape, self.closed, self.parts)

    def profiles(self, grey: PackedImage, shape: ArrayIn,
                 normals: Float[Array, "N 2"]) -> Float[Array, "K N"]:
        """The `(K, N)` grey-level profiles of `shape` along `normals` on one level's packed grey
        image (`PreparedImage.grey[level]`), sample `k` of landmark `i` at `[k, i]`."""
        return profiles_along(grey, shape, normals, self.n_samples, self.spacing)

    def edges(self, profile: Float[Array, "K N"],
              normals: Float[Array, "N 2"]) -> EdgeEvidence:
        """The strongest edge along each profile (`polarity`, `min_strength`): the suggested
        movement of every landmark and its weight (`jaxshape.image.EdgeEvidence`)."""
        return _edges_from_profiles(profile, normals, jnp.float32(self.spacing),
                                    jnp.float32(self.min_strength), polarity=self.polarity)

    def fitness(self, image: PreparedImage | PackedImage, shapes: ArrayIn,
                level: int = 0) -> Float[Array, "*B"]:
        """The contour fitness (`jaxshape.image.fitness`, with this measure's `n_samples`,
        `spacing`, `closed`, `parts` and `sigma`) of one shape `(N, 2)` or many `(..., N, 2)`
        on a prepared frame's edge strengths at `level` (or on a packed edge image). Pure:
        a shape with a non-finite landmark scores NaN."""
        edges = image.edges[level] if isinstance(image, PreparedImage) else image
        fit = compiled_fitness(self.closed, self.n_samples, self.spacing, False, self.parts)
        return fit(edges, shapes, jnp.float32(self.sigma), jnp.float32(1.0))


def check_measure(measure, n_landmarks: int) -> ContourMeasure:
    """`measure` as a `ContourMeasure` that can measure a contour of `n_landmarks`, or a
    `ValueError` naming `measure` (or `model` / `parts`, from `check_landmarks`)."""
    if not isinstance(measure, ContourMeasure):
        raise ValueError(f"measure: expected a jaxshape.image.ContourMeasure, got "
                         f"{type(measure).__name__}")
    measure.check_landmarks(n_landmarks)
    return measure


def check_frames(frames, min_size: int = 1):
    """A `(T, H, W)` stack of grey frames as a finite float32 JAX array (uint8 divided by
    255), `T >= 1` and `H, W >= min_size`, or a `ValueError` naming `frames`."""
    if not isinstance(frames, jax.Array):
        try:
            frames = np.asarray(frames)
        except Exception as exc:
            raise ValueError(f"frames: expected a numeric (T, H, W) array, got "
                             f"{type(frames).__name__} ({exc})") from None
    if frames.dtype == np.uint8:
        frames = jnp.asarray(frames, jnp.float32) / 255.0
    frames = as_float_array(frames, "frames")
    if frames.ndim != 3 or frames.shape[0] < 1 or min(frames.shape[1:]) < min_size:
        size = "" if min_size <= 1 else f" and H, W >= {min_size}"
        raise ValueError(f"frames: expected a (T, H, W) stack of grey frames with T >= 1"
                         f"{size}, got shape {tuple(frames.shape)}")
    check_finite(frames, "frames")
    return jnp.asarray(frames, jnp.float32)


@functools.partial(jax.jit, static_argnums=(2, 3))
def _prepare_jit(measure, image, levels, grey):
    return measure._prepare(image, levels, grey)
