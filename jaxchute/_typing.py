"""The types of the public API's arguments and results (jaxtyping): what the signatures
promise, and what the tests check at run time (`tests/conftest.py` wraps every public
function in `jaxtyping.jaxtyped` with beartype)."""

from collections.abc import Sequence

from jaxtyping import Array, ArrayLike, Float, Real

Scalar = Real[ArrayLike, ""]  # one thickness, angle or top temperature (a tracer under vmap)
Angles = Real[ArrayLike, " n"] | Sequence[float]  # a 1-d set of angles, in degrees
Points = Real[ArrayLike, "..."] | Sequence  # anything that broadcasts against the other
ScalarResult = Float[Array, ""]
CurveResult = Float[Array, " n"]  # one value per angle of an `Angles` argument
