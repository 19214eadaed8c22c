"""The estimator registry: every entry's class declares its capabilities, and one that does not is refused."""

from __future__ import annotations

import pytest

from compare.estimators import ENTRIES, EstimatorEntry
from fusion.capabilities import Capabilities, DeclaresCapabilities
from fusion.errors import ConfigError


@pytest.mark.parametrize("entry", [e for e in ENTRIES if e.name != "filterpy-ekf"], ids=lambda e: e.name)
def test_every_registered_class_declares_its_capabilities(entry):
    assert isinstance(entry.estimator_class, DeclaresCapabilities)
    assert isinstance(entry.capabilities, Capabilities)
    assert entry.calibration_groups == entry.estimator_class.capabilities.calibration_groups


def test_the_calibrating_estimators_are_the_paper_ekf_and_the_smoothers():
    calibrating = {e.name for e in ENTRIES if e.can_calibrate}
    assert calibrating == {"ekf", "smoother", "smoother-batch", "smoother-offline", "filterpy-ekf"}


def test_a_class_without_capabilities_is_an_error_naming_it():
    entry = EstimatorEntry("plain", "collections", "OrderedDict", "plain", "k", "k")
    with pytest.raises(ConfigError, match=r"'plain'.*collections\.OrderedDict declares no `capabilities`"):
        assert entry.can_calibrate


def test_the_smoothers_declare_a_smoothed_output_and_only_the_fixed_lag_ones_a_lag():
    smoothing = {e.name for e in ENTRIES if e.name != "filterpy-ekf" and e.capabilities.produces_smoothed}
    lagged = {e.name for e in ENTRIES if e.name != "filterpy-ekf" and e.capabilities.has_lag}
    assert smoothing == {"smoother", "smoother-batch", "smoother-offline"}
    assert lagged == {"smoother", "smoother-batch"}


@pytest.mark.parametrize("declared", [{"has_lag": True}, {"has_lag": True, "produces_smoothed": True},
                                      {"has_lag": True, "options": {"lag_s"}}])
def test_a_lag_needs_a_smoothed_output_and_a_lag_option(declared):
    with pytest.raises(ValueError, match="has_lag needs produces_smoothed and a lag_s option"):
        Capabilities(**declared)
