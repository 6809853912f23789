"""The array types of the model's annotations (``numpy.typing``); docs/testing.md, "Types"."""

from typing import TypeAlias

import numpy as np
from numpy.typing import NDArray

#: A float64 array of any shape: states, inputs, matrices (in the SI units of what it holds).
FloatArray: TypeAlias = NDArray[np.float64]
#: A complex128 array: eigenvalues, 1/s.
ComplexArray: TypeAlias = NDArray[np.complex128]
