"""The hindsight bound on constant calibration: its grid, its geometry variants, and what it finds on a sim."""

from __future__ import annotations

import numpy as np
import pytest

from compare.io.config import robot_config_mapping
from compare.sim.simulator import simulated_log
from compare.studies.calibration_bound import BoundGrid, calibration_bound, geometry_variant
from compare.studies.windows import WindowSpec
from fusion.errors import ConfigError


def test_the_grid_holds_the_nominal_first_and_every_combination():
    grid = BoundGrid((-1e-4, 0.0, 2e-4), (1.0, 1.02), (0.0,), (0.9, 1.0))
    points = grid.points()
    assert points[0] == (0.0, 1.0, 0.0, 1.0)
    assert len(points) == len(set(points)) == 3 * 2 * 1 * 2
    assert (2e-4, 1.02, 0.0, 0.9) in points


def test_without_a_gyro_the_bias_axis_is_not_run(robot):
    from compare.io.config import builtin_config, load_robot_config

    grid = BoundGrid((-1e-4, 0.0, 2e-4), (1.0, 1.02), (0.0,), (1.0,))
    assert grid.for_robot(robot) is grid  # yape has a gyro
    no_gyro = grid.for_robot(load_robot_config(builtin_config("robots", "mrclam.yaml")))
    assert no_gyro.points() == [(0.0, 1.0, 0.0, 1.0), (0.0, 1.02, 0.0, 1.0)]


@pytest.mark.parametrize("kwargs, axis", [
    ({"bias_offsets_rad_s": (1e-4,)}, "bias_offsets_rad_s"),          # no nominal point to divide by
    ({"radius_scales": (0.99, 1.01)}, "radius_scales"),
    ({"radius_asymmetries": (0.01,)}, "radius_asymmetries"),
    ({"track_scales": (2.0,)}, "track_scales"),
    ({"radius_scales": (1.0, -1.0)}, "radius_scales"),                # impossible values
    ({"track_scales": (0.0, 1.0)}, "track_scales"),
    ({"radius_asymmetries": (0.0, 1.0)}, "radius_asymmetries"),
    ({"bias_offsets_rad_s": (0.0, float("nan"))}, "bias_offsets_rad_s"),
    ({"track_scales": ()}, "track_scales"),
])
def test_impossible_grids_are_config_errors_naming_the_axis(kwargs, axis):
    with pytest.raises(ConfigError, match=axis):
        BoundGrid(**kwargs)


def test_a_variant_moves_the_geometry_and_every_source_that_reads_it(robot):
    g = robot.geometry
    v = geometry_variant(robot, 5e-4, 1.02, 0.01, 1.5)
    assert v.geometry.gyro_bias_rad_s == pytest.approx(g.gyro_bias_rad_s + 5e-4, abs=1e-15)
    assert v.geometry.wheel_radius_right_m == pytest.approx(g.wheel_radius_right_m * 1.02 * 1.01, rel=1e-14)
    assert v.geometry.wheel_radius_left_m == pytest.approx(g.wheel_radius_left_m * 1.02 * 0.99, rel=1e-14)
    assert v.geometry.track_width_m == pytest.approx(g.track_width_m * 1.5, rel=1e-14)
    # the gyro's model carries the track it divides by: it must follow the geometry
    assert v.sources["gyro"].model.track_width_m == pytest.approx(g.track_width_m * 1.5, rel=1e-14)
    moved, nominal = robot_config_mapping(v), robot_config_mapping(robot)
    assert moved.pop("geometry") != nominal.pop("geometry")
    assert moved == nominal  # noise, estimator settings, frames, limits as they were
    assert robot_config_mapping(geometry_variant(robot, 0.0, 1.0, 0.0, 1.0)) == robot_config_mapping(robot)


def test_on_a_sim_the_true_constants_bound_the_drift_far_below_the_nominal(robot):
    # the simulator's radii and bias differ from the nominal geometry by known constants (its calibration
    # truth): the grid point at those constants must be the best, and cut the drift; the nominal's ratio is 1
    log = simulated_log(0)
    truth = log.calibration_truth
    g = robot.geometry
    scale = 0.5 * (truth.RR.mean() / g.wheel_radius_right_m + truth.RL.mean() / g.wheel_radius_left_m)
    asym = truth.RR.mean() / (g.wheel_radius_right_m * scale) - 1.0
    bias = float(truth.b.mean()) - g.gyro_bias_rad_s
    grid = BoundGrid((0.0, bias), (1.0, scale), (0.0, asym), (1.0,))
    spec = WindowSpec(120.0, 140.0)
    bound = calibration_bound(log, robot, spec, grid, workers=2)
    assert len(bound.starts_s) >= 2
    nominal = bound.points[0]
    assert (nominal.bias_offset_rad_s, nominal.radius_scale, nominal.asymmetry) == (0.0, 1.0, 0.0)
    assert nominal.ratio_median == 1.0 and nominal.drift_m == bound.nominal_drift_m
    best = bound.best
    assert (best.bias_offset_rad_s, best.radius_scale, best.asymmetry) == pytest.approx((bias, scale, asym))
    assert best.ratio_median < 0.3
    assert all(d is not None and np.isfinite(d) for p in bound.points for d in p.drift_m)
    d = bound.to_dict()
    assert d["best"]["ratio_median"] == best.ratio_median and len(d["points"]) == 8
    # the worker processes computed what one process computes, point by point
    serial = calibration_bound(log, robot, spec, BoundGrid((0.0, bias), (1.0,), (0.0,), (1.0,)), workers=1)
    by_point = {(p.bias_offset_rad_s, p.radius_scale, p.asymmetry): p.drift_m for p in bound.points}
    assert [p.drift_m for p in serial.points] == [by_point[(0.0, 1.0, 0.0)], by_point[(bias, 1.0, 0.0)]]


def test_a_log_without_room_for_one_window_is_a_config_error(robot):
    with pytest.raises(ConfigError, match="sliding windows 1000:20: no window on log"):
        calibration_bound(simulated_log(0), robot, WindowSpec(1000.0, 20.0), BoundGrid((0.0,), (1.0,), (0.0,), (1.0,)))
    with pytest.raises(ConfigError, match="workers"):
        calibration_bound(simulated_log(0), robot, WindowSpec(), workers=0)
