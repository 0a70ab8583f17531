"""Layer 1: image evidence for shape fitting and tracking (Heap 1998, §2.2.3, §2.2.4, §6.3.1).

- Synthetic images of a shape with ground truth, and Gaussian pyramids (OpenCV, NumPy).
- Bilinear sampling and grey-level profiles along contour normals (`PackedImage`: the image
  padded and flattened, one windowed gather per sample).
- The strongest edge along each normal: the ASM's suggested movements and weights.
- `ContourMeasure`: every setting of the measurement along contour normals in one object,
  with pure methods to prepare a frame (`PreparedImage`), sample profiles, find edges and
  score fitness; the ASM, CONDENSATION, the hybrid tracker and refinement all take it.
- The contour fitness function shared by the ASM, CONDENSATION and the hybrid tracker, and a
  smooth variant for gradient-based refinement.
"""

from ._evidence import EdgeEvidence as EdgeEvidence
from ._evidence import edge_image as edge_image
from ._evidence import strongest_edges as strongest_edges
from ._fitness import fitness as fitness
from ._fitness import smooth_fitness as smooth_fitness
from ._measure import ContourMeasure as ContourMeasure
from ._measure import PreparedImage as PreparedImage
from ._profiles import PackedImage as PackedImage
from ._profiles import bilinear as bilinear
from ._profiles import pack_image as pack_image
from ._profiles import sample_profiles as sample_profiles
from ._pyramid import pyr_down as pyr_down
from ._pyramid import pyramid as pyramid
from ._pyramid import pyramid_levels as pyramid_levels
from ._render import render_shape as render_shape
from ._silhouette import CHANNELS as CHANNELS
from ._silhouette import ENTRY_EDGES as ENTRY_EDGES
from ._silhouette import STATUSES as STATUSES
from ._silhouette import Silhouette as Silhouette
from ._silhouette import Silhouettes as Silhouettes
from ._silhouette import arc_length_positions as arc_length_positions
from ._silhouette import distance_to_polyline as distance_to_polyline
from ._silhouette import extract_silhouette as extract_silhouette
from ._silhouette import extract_silhouettes as extract_silhouettes
from ._silhouette import silhouette_mask as silhouette_mask
from ._silhouette import to_channel as to_channel
from ._video import FOURCCS as FOURCCS
from ._video import VideoInfo as VideoInfo
from ._video import annotate as annotate
from ._video import iter_frames as iter_frames
from ._video import read_frames as read_frames
from ._video import silhouettes_from_video as silhouettes_from_video
from ._video import video_info as video_info
from ._video import write_images as write_images
from ._video import write_video as write_video
from ._volume import ProfileEdges as ProfileEdges
from ._volume import median_filter_3d as median_filter_3d
from ._volume import otsu_threshold as otsu_threshold
from ._volume import preprocess_volume as preprocess_volume
from ._volume import profile_edges as profile_edges
from ._volume import resample_slices as resample_slices
from ._volume import sample_volume as sample_volume
from ._volume import threshold_volume as threshold_volume
