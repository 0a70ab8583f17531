"""The geometry layer's internal API: the argument checks the higher layers' entry points
share, declared in one place so that no other package reaches into this one's private
modules. Not a user's API (that is `jaxshape.geometry`)."""

from ._contour import check_parts
from ._similarity import check_similarity2d

__all__ = ["check_parts", "check_similarity2d"]
