"""The reference estimators' front end: non-finite and (under the drop policy) late samples are dropped and
counted, the rest kept in order, an absurd sample is an error naming the source."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.admission import MeasurementAdmission
from compare.io.config import load_robot_config
from fusion.errors import EstimatorError
from fusion.types import Measurement

MODELS = {name: src.model for name, src in load_robot_config().sources.items()}


def _encoders(t_s: float, value=(1.0, 1.0)) -> Measurement:
    return Measurement(t_s, "encoders", np.array(value, dtype=float))


@pytest.mark.parametrize("drop_late, expected_kept, expected_dropped", [
    (True, [1.0, 1.2], {"non-finite": 1, "late:encoders": 2}),
    (False, [0.5, 1.0, 0.9, 1.2], {"non-finite": 1}),
])
def test_admit_drops_and_counts(drop_late, expected_kept, expected_dropped):
    admission = MeasurementAdmission("test", MODELS, drop_late=drop_late)
    tick = [_encoders(0.5), _encoders(1.0), _encoders(1.1, (np.nan, 1.0)), _encoders(0.9), _encoders(1.2)]
    kept = admission.admit(tick, t_previous_s=0.95)
    assert [m.t for m in kept] == expected_kept
    assert admission.dropped == expected_dropped


def test_the_first_tick_has_no_late_samples():
    admission = MeasurementAdmission("test", MODELS, drop_late=True)
    assert len(admission.admit([_encoders(-5.0), _encoders(0.0)], t_previous_s=None)) == 2
    assert admission.dropped == {}


def test_count_and_reset():
    admission = MeasurementAdmission("test", MODELS, drop_late=False)
    admission.count("gated:gnss")
    admission.count("gated:gnss")
    assert admission.dropped == {"gated:gnss": 2}
    admission.reset()
    assert admission.dropped == {}


def test_an_absurd_sample_is_an_error_naming_the_estimator_and_the_source():
    admission = MeasurementAdmission("test", MODELS, drop_late=False)
    with pytest.raises(EstimatorError, match=r"test: source 'encoders' at t=1\.000000 s: value\[0\] = 1000000\.0 is beyond"):
        admission.admit([_encoders(1.0, (1e6, 1.0))], t_previous_s=0.5)
