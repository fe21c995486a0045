"""Array types shared by the annotations of ``control`` (numpy's typing, no runtime role).

The numba kernels take and fill float64 and int64 arrays; their Python signatures
name them with these aliases (numba itself ignores annotations and compiles for the
arrays it is given).
"""

from __future__ import annotations

from typing import TypeAlias

import numpy as np
import numpy.typing as npt

#: A float64 array: states, trajectories, gains, metrics.
FloatArray: TypeAlias = npt.NDArray[np.float64]
#: An int64 array: the Hall kernel's integer state.
IntArray: TypeAlias = npt.NDArray[np.int64]
