"""Plain JSON for results written to disk (no pickles): one conversion for every writer."""

from __future__ import annotations

import math


def plain(x, nonfinite: str = "string"):
    """`x` made JSON-ready: dicts with str keys, tuples and arrays (anything with ``tolist``:
    NumPy, JAX) as lists, NumPy scalars as numbers, other objects as their text. JSON has no
    NaN or infinity: a non-finite float becomes its text (``"nan"``, ``"inf"``) with
    ``nonfinite="string"``, or null with ``nonfinite="null"``."""
    if isinstance(x, dict):
        return {str(k): plain(v, nonfinite) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [plain(v, nonfinite) for v in x]
    if hasattr(x, "tolist") and not isinstance(x, (str, bytes)):
        return plain(x.tolist(), nonfinite)
    if isinstance(x, bool) or x is None or isinstance(x, (int, str)):
        return x
    if isinstance(x, float):
        if math.isfinite(x):
            return x
        return str(x) if nonfinite == "string" else None
    return str(x)
