"""Small array helpers for the hot loops (pure).

``np.clip`` goes through two Python wrappers before its ufunc; on the few-element arrays of a
simulation step that overhead is most of its cost. :func:`clip` is the same selection
(``min(max(a, lo), hi)``, NaN propagated) in two ufunc calls, bit-identical to ``np.clip``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike


def clip(a: ArrayLike, lo: ArrayLike, hi: ArrayLike) -> Any:
    """``np.clip(a, lo, hi)`` without its wrapper overhead (same values, same dtype)."""
    return np.minimum(np.maximum(a, lo), hi)
