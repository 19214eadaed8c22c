"""Which calibration groups a run estimates: the ``--calibrate`` option and the ablation over subsets.

``parse_calibrate("radii,bias")`` -> ("radii", "bias"); "all" -> every group;
"none" -> () (the paper's ablation: everything at nominal). ``ablation``
lists every subset of the groups, from none to all, for
``locbench compare --calibration ablation``; ``calibration_label`` names a
setting in tables and results ("off", "radii+bias", ...).
"""

from __future__ import annotations

from collections.abc import Sequence
from itertools import combinations
from typing import Any

import numpy as np

from fusion.errors import ConfigError
from fusion.state import GROUP_NAMES, calibration_groups

#: estimators that estimate calibration states (the references hold the nominal model)
CALIBRATING_ESTIMATORS = ("ekf", "smoother", "smoother-batch")


def parse_calibrate(text: str | None, option: str = "--calibrate") -> tuple[str, ...] | None:
    """``radii,bias`` | ``all`` | ``none`` -> the groups in canonical order (None for None)."""
    if text is None:
        return None
    text = str(text).strip()
    if text == "all":
        return GROUP_NAMES
    if text == "none":
        return ()
    names = [g.strip() for g in text.split(",") if g.strip()]
    if not names:
        raise ConfigError(f"{option} {text!r}: give groups ({', '.join(GROUP_NAMES)}), all or none")
    return calibration_groups(names, option)


def ablation(groups: Sequence[str] = GROUP_NAMES) -> tuple[tuple[str, ...], ...]:
    """Every subset of ``groups`` in canonical order: (), the singles, the pairs, ..., all."""
    groups = calibration_groups(groups, "ablation groups")
    return tuple(c for k in range(len(groups) + 1) for c in combinations(groups, k))


def calibration_label(value: Any) -> str:
    """'on' / 'off' for a bool, else the groups joined by '+' ('off' when empty)."""
    if isinstance(value, (bool, np.bool_)):
        return "on" if value else "off"
    groups = tuple(value or ())
    return "+".join(groups) if groups else "off"
