"""The image layer's internal API: what the fitting (`fit`), tracking (`track`) and 3D
(`mesh`) layers build on, declared in one place so that no other package reaches into this
one's private modules. Not a user's API (that is `jaxshape.image`): these are the packed
images, profile geometry, peak search and compiled kernels the higher layers compose, and
they change with them."""

from ._evidence import _edge_image as edge_strength_image
from ._evidence import _gaussian_taps as gaussian_taps
from ._evidence import _smooth_axis as smooth_axis
from ._evidence import _strongest_edges as strongest_edges_packed
from ._evidence import edge_image, edges_from_profiles
from ._fitness import _fitness_impl as fitness_impl
from ._fitness import compiled_fitness
from ._measure import check_frames, check_measure
from ._peaks import check_polarity, peak_changes
from ._profiles import (
    PackedImage,
    as_packed,
    check_image,
    check_profile_args,
    half_length,
    margin_for,
    profile_offsets,
    profile_points,
    profiles_along,
)
from ._profiles import _pack as pack
from ._pyramid import pyramid_levels
from ._render import _SUPERSAMPLE as SUPERSAMPLE
from ._render import (
    CanvasStyle,
    blur_and_noise,
    canvas_style,
    check_intensity,
    check_size,
    finish_canvas,
)
from ._render import _clutter as draw_clutter
from ._render import _fill as fill_polygons
from ._volume import _pack_volume as pack_volume
from ._volume import _sample_packed as sample_packed_volume
from ._volume import check_volume

__all__ = [
    "CanvasStyle", "PackedImage", "SUPERSAMPLE", "as_packed", "blur_and_noise", "canvas_style",
    "check_frames", "check_image", "check_intensity", "check_measure", "check_polarity",
    "check_profile_args", "check_size",
    "check_volume", "compiled_fitness", "draw_clutter", "edge_image", "edge_strength_image",
    "edges_from_profiles", "fill_polygons", "finish_canvas", "fitness_impl", "gaussian_taps",
    "half_length", "margin_for", "pack", "pack_volume", "peak_changes", "profile_offsets",
    "profile_points", "profiles_along", "pyramid_levels", "sample_packed_volume", "smooth_axis",
    "strongest_edges_packed",
]
