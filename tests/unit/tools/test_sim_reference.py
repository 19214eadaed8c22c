"""The recorded simulator numbers and their comparison (tests/sim_reference.py): what passes, what is caught."""

from __future__ import annotations

import copy
from types import SimpleNamespace

import numpy as np
import pytest

from tests.sim_reference import (
    RAD,
    RECORDED_RUNS,
    REFERENCE_FILE,
    TOLERANCE,
    M,
    column_summary,
    load_reference,
    mismatches,
    rows_summary,
    run_key,
    stamps_summary,
)


def _topics(position_m: np.ndarray, header_ns: np.ndarray):
    rows = SimpleNamespace(msgtype="geometry_msgs/msg/PoseStamped", header_ns=header_ns, receive_ns=header_ns + 5,
                           columns={"position": position_m, "orientation": np.tile([0.0, 0.0, 0.0, 1.0], (8, 1))})
    return {"/map_pose": rows}


POSITION = np.linspace(0.0, 35.0, 24).reshape(8, 3)
STAMPS = 1_700_000_000_000_000_000 + 100_000_000 * np.arange(8, dtype=np.int64)
RECORDED = rows_summary(_topics(POSITION, STAMPS))


def test_summaries_hold_counts_stamps_statistics_and_samples():
    assert stamps_summary(STAMPS) == {"count": 8, "first": int(STAMPS[0]), "last": int(STAMPS[-1]),
                                      "sum_offsets": 100_000_000 * 28}
    x = POSITION[:, 0]
    assert column_summary(POSITION)[0] == [x.mean(), x.std(), x[2], x[4], x[6]]
    assert column_summary(np.array([3, 4, 5])) == [12]  # integer columns: sums, exactly
    nan = column_summary(np.array([1.0, np.nan, 3.0, 5.0]))[0]
    assert nan[:2] == [3.0, pytest.approx(np.std([1.0, 3.0, 5.0]))] and np.isnan(nan[2])


def test_rounding_passes_and_a_change_beyond_the_tolerance_is_named():
    assert mismatches(rows_summary(_topics(POSITION * (1 + 1e-15), STAMPS)), RECORDED) == []
    assert mismatches(rows_summary(_topics(POSITION + 0.5 * M, STAMPS)), RECORDED) == []
    moved = POSITION.copy()
    moved[4, 1] += 10 * M  # one sample of one component, 10 nm
    missed = mismatches(rows_summary(_topics(moved, STAMPS)), RECORDED, "rows")
    assert missed and all(m.startswith("rows./map_pose.position[1] ") for m in missed), missed
    assert any("sample N/2" in m for m in missed)


def test_integer_stamps_are_exact():
    stamps = STAMPS.copy()
    stamps[3] += 1  # one nanosecond
    missed = mismatches(rows_summary(_topics(POSITION, stamps)), RECORDED, "rows")
    assert missed == [f"rows./map_pose.header_ns.sum_offsets: {100_000_000 * 28 + 1}, recorded {100_000_000 * 28} "
                      "(exactly)", f"rows./map_pose.receive_ns.sum_offsets: {100_000_000 * 28 + 1}, recorded "
                      f"{100_000_000 * 28} (exactly)"]


def test_a_missing_or_extra_column_is_caught():
    extra = copy.deepcopy(RECORDED)
    extra["/map_pose"]["covariance"] = [[0.0] * 5]
    assert mismatches(RECORDED, extra) and mismatches(extra, RECORDED)


def test_every_recorded_column_has_a_tolerance():
    reference = load_reference()
    assert sorted(reference) == sorted(run_key(seed, run) for seed, run in RECORDED_RUNS), REFERENCE_FILE
    for run in reference.values():
        assert mismatches(run, run) == []  # would raise KeyError for a column without a tolerance
    assert TOLERANCE["truth"][:3] == (M, M, RAD)
