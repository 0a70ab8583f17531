"""Automatic design of hybrid-PDM mappings (Heap 1998, §3.3): the 'compacter', with pivots
at existing landmarks, and the 'annotator', which finds rigid parts and the pivots between
them and augments the training shapes with them."""

from ._compacter import CompacterResult as CompacterResult
from ._compacter import compacter as compacter
from ._size import model_size as model_size
