"""Automatic design of hybrid-PDM mappings (Heap 1998, §3.3): the 'compacter', with pivots
at existing landmarks, and the 'annotator', which finds rigid parts and the pivots between
them and augments the training shapes with them."""

from ._annotator import AnnotatorResult as AnnotatorResult
from ._annotator import annotator as annotator
from ._annotator import annotator_batch as annotator_batch
from ._compacter import CompacterResult as CompacterResult
from ._compacter import compacter as compacter
from ._pair_pivots import PairPivots as PairPivots
from ._pair_pivots import pair_pivots as pair_pivots
from ._rigid_sets import distance_variance_matrix as distance_variance_matrix
from ._rigid_sets import grow_rigid_sets as grow_rigid_sets
from ._rigid_sets import rigid_threshold_for_noise as rigid_threshold_for_noise
from ._size import model_size as model_size
