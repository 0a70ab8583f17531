"""Layer 1: shape models behind one protocol (`AbstractShapeModel`)."""

from ._base import AbstractShapeModel as AbstractShapeModel
from ._hybrid import HybridPDM as HybridPDM
from ._mapping import HybridMapping as HybridMapping
from ._nearest import NearestExample as NearestExample
from ._pca import PCA as PCA
from ._pca import pca as pca
from ._pdm import PDM as PDM
from ._polynomial import PolynomialPDM as PolynomialPDM
