"""Layer 0: similarity transforms, weighted Procrustes alignment, contour geometry."""

from ._contour import contour_normals as contour_normals
from ._contour import contour_tangents as contour_tangents
from ._contour import resample_polyline as resample_polyline
from ._contour import signed_area as signed_area
from ._polar import from_cylindrical as from_cylindrical
from ._polar import from_polar as from_polar
from ._polar import from_spherical as from_spherical
from ._polar import local_frame_3d as local_frame_3d
from ._polar import to_cylindrical as to_cylindrical
from ._polar import to_polar as to_polar
from ._polar import to_spherical as to_spherical
from ._polar import wrap_angle as wrap_angle
from ._procrustes import ProcrustesResult as ProcrustesResult
from ._procrustes import align_shapes as align_shapes
from ._procrustes import centroid_size as centroid_size
from ._procrustes import landmark_weights as landmark_weights
from ._procrustes import procrustes as procrustes
from ._procrustes import tangent_scale as tangent_scale
from ._similarity import AbstractSimilarity as AbstractSimilarity
from ._similarity import Similarity2D as Similarity2D
from ._similarity import Similarity3D as Similarity3D
from ._similarity import estimate_similarity as estimate_similarity
from ._similarity import rotation_matrix_3d as rotation_matrix_3d
