"""The runtime type checker the test run applies to jaxshape (through jaxtyping's import
hook): beartype, with PEP 484's numeric tower so an `int` passes where a `float` is
annotated, as Python users expect."""

from beartype import BeartypeConf, beartype

check = beartype(conf=BeartypeConf(is_pep484_tower=True))
