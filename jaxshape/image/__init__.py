"""Layer 1: image evidence for shape fitting and tracking (Heap 1998, §2.2.3, §2.2.4, §6.3.1).

- Synthetic images of a shape with ground truth, and Gaussian pyramids (OpenCV, NumPy).
- Bilinear sampling and grey-level profiles along contour normals (`PackedImage`: one
  16-byte gather per sample).
- The strongest edge along each normal: the ASM's suggested movements and weights.
- The contour fitness function shared by the ASM, CONDENSATION and the hybrid tracker, and a
  smooth variant for gradient-based refinement.
"""

from ._evidence import EdgeEvidence as EdgeEvidence
from ._evidence import edge_image as edge_image
from ._evidence import strongest_edges as strongest_edges
from ._fitness import fitness as fitness
from ._fitness import smooth_fitness as smooth_fitness
from ._profiles import PackedImage as PackedImage
from ._profiles import bilinear as bilinear
from ._profiles import pack_image as pack_image
from ._profiles import sample_profiles as sample_profiles
from ._render import pyramid as pyramid
from ._render import render_shape as render_shape
