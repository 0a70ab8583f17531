"""Layer 1: shape models behind one protocol (`AbstractShapeModel`)."""

from ._base import AbstractShapeModel as AbstractShapeModel
from ._nearest import NearestExample as NearestExample
from ._pca import PCA as PCA
from ._pca import pca as pca
from ._pdm import PDM as PDM
from ._polynomial import PolynomialPDM as PolynomialPDM
