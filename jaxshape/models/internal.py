"""The model layer's internal API: what the fitting layer builds on, declared in one place
so that no other package reaches into this one's private modules. Not a user's API (that is
`jaxshape.models`)."""

from ._base import check_model, check_params

__all__ = ["check_model", "check_params"]
