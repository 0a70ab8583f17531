"""Layer 1: shape models behind one protocol (`AbstractShapeModel`)."""

from . import pivots as pivots
from ._base import AbstractShapeModel as AbstractShapeModel
from ._constraint_surface import ConstraintSurface as ConstraintSurface
from ._gmm import GaussianMixture as GaussianMixture
from ._gmm import fit_gmm as fit_gmm
from ._gmm import select_k_bic as select_k_bic
from ._hpdm import HPDM as HPDM
from ._hybrid import HybridPDM as HybridPDM
from ._kmeans import KMeansResult as KMeansResult
from ._kmeans import assign as assign
from ._kmeans import kmeans as kmeans
from ._kmeans import kmeans_plusplus as kmeans_plusplus
from ._kmeans import soft_assign as soft_assign
from ._mapping import HybridMapping as HybridMapping
from ._nearest import NearestExample as NearestExample
from ._patch_model import AbstractPatchModel as AbstractPatchModel
from ._patches import Patches as Patches
from ._pca import PCA as PCA
from ._pca import pca as pca
from ._pdm import PDM as PDM
from ._polynomial import PolynomialPDM as PolynomialPDM
