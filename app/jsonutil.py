"""JSON for core results: numpy arrays and scalars become lists and numbers."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any


def json_default(o):
    import numpy as np

    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    return str(o)


def to_plain(d: Any) -> Any:
    """``d`` as plain JSON types (a dict stays a dict; None becomes {})."""
    return json.loads(json.dumps(d if d is not None else {}, default=json_default))
