"""Type aliases shared across the package (shapes in the annotations)."""

from jaxtyping import Array, ArrayLike, Float

Scalar = Float[Array, ""]
ScalarLike = Float[ArrayLike, ""] | float
HillState = Float[Array, "6"]
"""Hill-frame state in the thesis order [x, ẋ, y, ẏ, z, ż], km and km/s."""
Control = Float[Array, "3"]
"""Control acceleration [a_x, a_y, a_z] in the Hill frame, km/s²."""
Vector3 = Float[Array, "3"]
Matrix3 = Float[Array, "3 3"]

__all__ = ["Array", "ArrayLike", "Float", "Scalar", "ScalarLike", "HillState", "Control",
           "Vector3", "Matrix3"]
