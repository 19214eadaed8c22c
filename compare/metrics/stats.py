"""Named statistics of error arrays, and JSON-safe numbers."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np


def json_float(value: Any) -> float | None:
    """A JSON-safe float: NaN and infinities become None."""
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


@dataclass(frozen=True)
class ErrorStats:
    """Named statistics of an error array (units of the errors): rmse, mean, median, p95, max, count.

    Non-finite entries are ignored; with no finite entry every statistic is NaN and count 0.
    """

    rmse: float
    mean: float
    median: float
    p95: float
    max: float
    count: int

    @classmethod
    def from_errors(cls, errors: Any) -> ErrorStats:
        e = np.asarray(errors, dtype=float).reshape(-1)
        e = e[np.isfinite(e)]
        if e.size == 0:
            nan = float("nan")
            return cls(nan, nan, nan, nan, nan, 0)
        return cls(
            rmse=float(np.sqrt(np.mean(e**2))),
            mean=float(np.mean(e)),
            median=float(np.median(e)),
            p95=float(np.percentile(e, 95)),
            max=float(np.max(e)),
            count=int(e.size),
        )

    def to_dict(self) -> dict[str, Any]:
        return {k: (v if k == "count" else json_float(v)) for k, v in asdict(self).items()}
