"""Results as strict JSON: what reports and summaries write."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["json_ready"]


def json_ready(obj: Any, digits: int | None = None) -> Any:
    """A JSON-ready copy of ``obj``: arrays to lists, numpy scalars to Python numbers,
    NaN and infinities to null (strict JSON has neither), paths to text; with
    ``digits``, floats rounded to that many decimals (reports meant to be read)."""
    if isinstance(obj, dict):
        return {str(k): json_ready(v, digits) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_ready(v, digits) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_ready(obj.tolist(), digits)
    if isinstance(obj, bool | np.bool_):
        return bool(obj)
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        v = float(obj)
        if not np.isfinite(v):
            return None
        return v if digits is None else round(v, digits)
    if isinstance(obj, Path):
        return str(obj)
    return obj
