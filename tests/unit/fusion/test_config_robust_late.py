"""Robust losses, the late-measurement policy and the capability check (fusion.config, fusion.capabilities)."""

from __future__ import annotations

import copy

import pytest
import yaml

from compare.io.config import builtin_config, load_robot_config, robot_config_mapping
from fusion.capabilities import Capabilities
from fusion.config import DEFAULT_ROBUST_K, RobotConfig, RobustLoss
from fusion.errors import ConfigError
from fusion.types import Measurement


@pytest.fixture(scope="module")
def yape_mapping():
    return yaml.safe_load(builtin_config("robots", "yape.yaml").read_text())


def _config(mapping, **changes):
    data = copy.deepcopy(mapping)
    if "estimator__calibrate" in changes:
        data["estimator"].pop("calibration", None)
    for path, value in changes.items():
        *parents, leaf = path.split("__")
        node = data
        for p in parents:
            node = node.setdefault(p, {})
        node[leaf] = value
    return RobotConfig.from_mapping(data, where="test.yaml")


def test_robust_kernels_parse_with_default_widths(yape_mapping):
    c = _config(yape_mapping, sources__gnss__robust={"kernel": "huber"}, sources__map_pose__robust={"kernel": "cauchy",
                                                                                                    "k": 3.0})
    assert c.sources["gnss"].loss == RobustLoss("huber", k=DEFAULT_ROBUST_K["huber"])
    assert c.sources["gnss"].loss.k == pytest.approx(1.345)
    assert c.sources["map_pose"].loss.k == 3.0
    assert c.sources["encoders"].loss.kernel == "none"


def test_gate_probability_is_the_short_form_of_a_gate(yape_mapping):
    short = _config(yape_mapping, sources__gnss__gate_probability=0.997).sources["gnss"]
    long = _config(yape_mapping, sources__gnss__robust={"kernel": "gate", "probability": 0.997}).sources["gnss"]
    assert short.loss == long.loss == RobustLoss("gate", probability=0.997)
    assert short.gate_probability == 0.997 and long.gate_probability is None


@pytest.mark.parametrize("robust, message", [
    ({"kernel": "tukey"}, r"test\.yaml: sources\.gnss\.robust\.kernel must be one of none, gate, huber, cauchy"),
    ({"kernel": "gate"}, r"sources\.gnss\.robust: .*probability of a gate must lie in \(0, 1\)"),
    ({"kernel": "gate", "probability": 1.0}, r"probability of a gate must lie in \(0, 1\), got 1\.0"),
    ({"kernel": "huber", "k": -1.0}, r"robust\.k must be a positive width"),
    ({"kernel": "huber", "probability": 0.9}, r"probability applies to kernel gate only"),
    ({"kernel": "gate", "probability": 0.9, "k": 2.0}, r"k applies to kernels huber and cauchy only"),
    ({"kernel": "huber", "width": 2.0}, r"sources\.gnss\.robust: unknown key\(s\) width"),
    ({"k": 2.0}, r"sources\.gnss\.robust: missing required key\(s\) kernel"),
])
def test_bad_robust_config_names_the_key(yape_mapping, robust, message):
    with pytest.raises(ConfigError, match=message):
        _config(yape_mapping, sources__gnss__robust=robust)


def test_gate_probability_and_robust_together_is_an_error(yape_mapping):
    with pytest.raises(ConfigError, match=r"sources\.gnss: give gate_probability .* or robust, not both"):
        _config(yape_mapping, sources__gnss__gate_probability=0.99, sources__gnss__robust={"kernel": "huber"})


def test_late_policy_and_history(yape_mapping):
    c = _config(yape_mapping, estimator__late_measurements="replay", estimator__history_s=3.5)
    assert c.estimator.late_measurements == "replay" and c.estimator.history_s == 3.5
    assert load_robot_config().estimator.late_measurements is None  # each estimator's own default
    with pytest.raises(ConfigError, match=r"test\.yaml: estimator\.late_measurements must be one of apply, drop, replay"):
        _config(yape_mapping, estimator__late_measurements="smooth")
    with pytest.raises(ConfigError, match=r"estimator\.history_s must be a positive number of seconds, got -1\.0"):
        _config(yape_mapping, estimator__history_s=-1.0)


def test_resolved_config_keeps_robust_and_late_settings(yape_mapping):
    c = _config(yape_mapping, sources__gnss__robust={"kernel": "cauchy", "k": 2.0}, sources__map_pose__gate_probability=0.99,
                estimator__late_measurements="drop", estimator__history_s=1.5)
    again = RobotConfig.from_mapping(robot_config_mapping(c), where="resolved")
    assert again.sources["gnss"].loss == RobustLoss("cauchy", k=2.0)
    assert again.sources["map_pose"].loss == RobustLoss("gate", probability=0.99)
    assert (again.estimator.late_measurements, again.estimator.history_s) == ("drop", 1.5)


def test_measurement_arrival_defaults_to_its_stamp():
    assert Measurement(1.5, "gyro", [0.0]).arrival == 1.5
    assert Measurement(1.5, "gyro", [0.0], t_arrival=2.0).arrival == 2.0


CAPS = Capabilities(robust_kernels={"gate"}, late_policies={"apply", "drop"}, calibration_groups={"radii"},
                    fused_kinds={"encoders", "gyro", "gnss"}, options={"lag_s"})


def test_capabilities_refuse_what_they_cannot_honour(yape_mapping):
    base = _config(yape_mapping, estimator__calibrate=["radii"])
    CAPS.check("demo", base)  # nothing it cannot honour
    CAPS.check("demo", _config(yape_mapping, estimator__calibrate=["radii"], sources__gnss__gate_probability=0.99))
    # a kernel on a source kind it does not fuse does not concern it
    CAPS.check("demo", _config(yape_mapping, estimator__calibrate=["radii"],
                               sources__map_pose__robust={"kernel": "huber"}))
    with pytest.raises(ConfigError, match=r"sources\.gnss\.robust\.kernel: demo cannot apply a 'huber' loss "
                                          r"\(it supports: gate, none\)"):
        CAPS.check("demo", _config(yape_mapping, estimator__calibrate=["radii"], sources__gnss__robust={"kernel": "huber"}))
    with pytest.raises(ConfigError, match=r"estimator\.late_measurements: demo cannot honour 'replay' "
                                          r"\(it supports: apply, drop\)"):
        CAPS.check("demo", _config(yape_mapping, estimator__calibrate=["radii"], estimator__late_measurements="replay"))
    with pytest.raises(ConfigError, match=r"estimator\.calibrate: demo cannot calibrate bias \(it can calibrate: radii\)"):
        CAPS.check("demo", _config(yape_mapping))
    with pytest.raises(ConfigError, match=r"sources\.gnss\.gate_probability: nothing cannot apply a 'gate' loss"):
        Capabilities(calibration_groups={"radii", "bias"}).check(
            "nothing", _config(yape_mapping, sources__gnss__gate_probability=0.99))


def test_capabilities_refuse_unknown_options():
    CAPS.check_options("demo", {"lag_s": 1.0})
    with pytest.raises(ConfigError, match=r"demo: unknown option\(s\) lags, rate \(its options: lag_s\)"):
        CAPS.check_options("demo", {"lags": 1.0, "rate": 2})
    with pytest.raises(ValueError, match="unknown robust kernel"):
        Capabilities(robust_kernels={"tukey"})
