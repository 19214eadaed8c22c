"""Reviewed regression baselines: load, compare a measured figure with its entry, write the file.

An entry (one figure) of ``tests/regression/real_logs.yaml``::

    husky.ekf.cal_on.drift_m:
      what: "EKF with calibration, ...: error vs GNSS at the end of the window [m]"
      group: husky_ekf            # the function of tests/real_log_figures.py.GROUPS computing it
      value: 16.44                # measured with the committed code and configs (4 significant digits)
      tolerance: {rel: 0.03}      # the band around value: rel (fraction of |value|) or abs (figure's unit)
      better: lower               # lower | higher | none

Verdicts: inside the band, ``ok``. Outside it on the worse side (either side for
``better: none``), ``regression``: the test fails. Outside it on the better side,
``improvement``: the test passes and warns, so an intended improvement does not break
the suite; recording it (``python tests/update_baselines.py``) makes the new value the
one later changes are held to. A figure that is not finite is always a regression.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import yaml

BASELINE_FILE = Path(__file__).resolve().parent / "regression" / "real_logs.yaml"
UPDATE_COMMAND = "python tests/update_baselines.py"
DIRECTIONS = ("lower", "higher", "none")
SIGNIFICANT_DIGITS = 4


class BaselineImprovement(UserWarning):
    """A figure is better than its baseline by more than the tolerance."""


@dataclass(frozen=True)
class Entry:
    name: str
    what: str
    group: str
    value: float
    tolerance: dict[str, float]
    better: str

    def band(self) -> float:
        if "rel" in self.tolerance:
            return abs(self.value) * self.tolerance["rel"]
        return self.tolerance["abs"]

    def check(self, measured: float) -> Verdict:
        band = self.band()
        where = (f"{self.name} = {measured:.6g}, baseline {self.value:.6g} +- {band:.3g} "
                 f"({self.what})")
        if not math.isfinite(measured):
            return Verdict("regression", f"{where}: not finite")
        delta = measured - self.value
        if abs(delta) <= band:
            return Verdict("ok", where)
        improved = (self.better == "lower" and delta < 0) or (self.better == "higher" and delta > 0)
        if improved:
            return Verdict("improvement", f"{where}: better than the baseline; record it with {UPDATE_COMMAND}")
        side = "changed" if self.better == "none" else f"worse (better is {self.better})"
        return Verdict("regression", f"{where}: {side} beyond the tolerance; if intended, run {UPDATE_COMMAND} "
                                     "and commit the reviewed diff")

    def to_mapping(self) -> dict:
        return {"what": self.what, "group": self.group, "value": self.value, "tolerance": dict(self.tolerance),
                "better": self.better}


@dataclass(frozen=True)
class Verdict:
    kind: str  # ok | improvement | regression
    message: str

    @property
    def ok(self) -> bool:
        return self.kind != "regression"


def rounded(value: float) -> float:
    """The value as stored: SIGNIFICANT_DIGITS significant digits (a recomputation changes one line or none)."""
    return float(f"{value:.{SIGNIFICANT_DIGITS}g}") if math.isfinite(value) else value


def entry_from_mapping(name: str, data: object, where: str) -> Entry:
    if not isinstance(data, dict) or set(data) != {"what", "group", "value", "tolerance", "better"}:
        raise ValueError(f"{where}: {name}: needs exactly the keys what, group, value, tolerance, better")
    tol = data["tolerance"]
    if not (isinstance(tol, dict) and len(tol) == 1 and set(tol) <= {"rel", "abs"}
            and isinstance(next(iter(tol.values())), int | float) and next(iter(tol.values())) >= 0):
        raise ValueError(f"{where}: {name}.tolerance must be {{rel: r}} or {{abs: a}} with a number >= 0")
    if data["better"] not in DIRECTIONS:
        raise ValueError(f"{where}: {name}.better must be one of {', '.join(DIRECTIONS)}")
    if not isinstance(data["value"], int | float):
        raise ValueError(f"{where}: {name}.value must be a number")
    return Entry(name, str(data["what"]), str(data["group"]), float(data["value"]),
                 {k: float(v) for k, v in tol.items()}, data["better"])


def load_baseline(path: Path = BASELINE_FILE) -> dict[str, Entry]:
    data = yaml.safe_load(path.read_text()) or {}
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a mapping of figure name -> entry")
    return {name: entry_from_mapping(name, value, str(path)) for name, value in data.items()}


HEADER = f"""\
# Regression figures of the real logs in ../shared/data: the values the committed code and
# configs produce, each with the band it may move in. tests/integration/test_real_logs.py recomputes every
# figure (tests/real_log_figures.py says how) and compares it with this file.
#
# Do not edit values by hand. After an intended change, run
#     {UPDATE_COMMAND} [GROUP ...]
# which recomputes the figures and rewrites this file, and review the diff: one line per
# figure that moved.
#
# value: as measured (4 significant digits); tolerance: rel (fraction of |value|) or abs (in
# the figure's unit); better: lower | higher | none. Beyond the band on the worse side (or on
# either side for none) the test fails; on the better side it passes with a warning
# (BaselineImprovement) until the new value is recorded. Tolerances and directions are
# reviewed here; the update command keeps them.
"""


def render(entries: dict[str, Entry]) -> str:
    """The baseline file: HEADER, then one block per figure in name order (stable, diff-friendly)."""
    lines = [HEADER]
    for name in sorted(entries):
        e = entries[name]
        (kind, amount), = e.tolerance.items()
        lines += [f"{name}:",
                  f"  what: {json.dumps(e.what)}",
                  f"  group: {e.group}",
                  f"  value: {rounded(e.value)!r}",
                  f"  tolerance: {{{kind}: {amount!r}}}",
                  f"  better: {e.better}",
                  ""]
    return "\n".join(lines)
