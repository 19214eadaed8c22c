"""Robust losses in the EKF (issue 12 item 3): gate, huber and cauchy against a GNSS jump at RTK sigma.

A multipath jump of several metres, reported with the receiver's RTK
sigma (2 cm), while the map pose keeps reporting the truth: without a
kernel the filter follows the GNSS; with one it must hold the map pose.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from compare.harness.runner import tick_schedule
from compare.io.config import load_robot_config
from compare.sim.simulator import simulated_log
from fusion import _ekf_kernels as kernels
from fusion import ekf_reference
from fusion.config import RobustLoss
from fusion.ekf import Ekf

CONFIG = load_robot_config()
DURATION_S = 60.0
JUMP_M = np.array([6.0, -3.0])
JUMP_FROM_S, JUMP_TO_S = 30.0, 36.0


def with_loss(config, loss: RobustLoss, sources=("gnss", "map_pose")):
    return replace(config, sources={n: replace(s, robust=loss, gate_probability=None) if n in sources else s
                                    for n, s in config.sources.items()})


LOSSES = {
    "none": RobustLoss(),
    "gate": RobustLoss("gate", probability=0.999),
    "huber": RobustLoss("huber"),
    "cauchy": RobustLoss("cauchy"),
}


@pytest.fixture(scope="module")
def clean():
    log = simulated_log(0)
    ticks = tick_schedule(log, CONFIG.estimator.rate_hz)
    t0 = ticks[0].t
    pairs = [(tk.t, list(tk.measurements)) for tk in ticks if tk.t <= t0 + DURATION_S]
    t = np.array([p[0] for p in pairs])
    truth_xy, _ = log.reference.interpolate(t)
    return pairs, truth_xy, t0


@pytest.fixture(scope="module")
def jumped(clean):
    pairs, truth_xy, t0 = clean
    out = []
    for t, ms in pairs:
        row = []
        for m in ms:
            if m.source == "gnss" and t0 + JUMP_FROM_S <= m.t < t0 + JUMP_TO_S:
                m = replace(m, value=m.value + JUMP_M)
            row.append(m)
        out.append((t, row))
    return out


def run(config, ticks, backend="compiled"):
    return Ekf(config, backend=backend).run_ticks(ticks)


def max_error_in_jump(run_, truth_xy, t0):
    sel = (run_.t >= t0 + JUMP_FROM_S) & (run_.t < t0 + JUMP_TO_S + 2.0)
    return float(np.max(np.linalg.norm(run_.x[sel, :2] - truth_xy[sel], axis=1)))


def test_without_a_kernel_the_jump_pulls_the_estimate_off(clean, jumped):
    _, truth_xy, t0 = clean
    assert max_error_in_jump(run(CONFIG, jumped), truth_xy, t0) > 2.0


@pytest.mark.parametrize("kernel", ["gate", "huber", "cauchy"])
def test_each_kernel_holds_the_map_pose_through_the_jump(clean, jumped, kernel):
    _, truth_xy, t0 = clean
    config = with_loss(CONFIG, LOSSES[kernel])
    err = max_error_in_jump(run(config, jumped), truth_xy, t0)
    assert err < 0.25, f"{kernel}: max position error {err:.3f} m during the jump"


@pytest.mark.parametrize("kernel", ["huber", "cauchy"])
def test_without_outliers_the_kernel_changes_the_estimate_little(clean, kernel):
    pairs, truth_xy, _ = clean
    plain = run(CONFIG, pairs)
    robust = run(with_loss(CONFIG, LOSSES[kernel]), pairs)
    moved = np.linalg.norm(robust.x[:, :2] - plain.x[:, :2], axis=1)
    assert np.max(moved) < 0.05
    rmse_plain = np.sqrt(np.mean(np.sum((plain.x[:, :2] - truth_xy) ** 2, axis=1)))
    rmse_robust = np.sqrt(np.mean(np.sum((robust.x[:, :2] - truth_xy) ** 2, axis=1)))
    assert rmse_robust < 1.2 * rmse_plain + 0.005


@pytest.mark.portable
@pytest.mark.parametrize("kernel", ["gate", "huber", "cauchy"])
def test_both_backends_and_both_paths_agree_under_each_kernel(jumped, kernel):
    ticks = jumped[: 60 * 40]
    config = with_loss(CONFIG, LOSSES[kernel])
    compiled = run(config, ticks, "compiled")
    numpy_ = run(config, ticks, "numpy")
    assert np.max(np.abs(compiled.x - numpy_.x)) <= 1e-9
    assert np.max(np.abs(compiled.P - numpy_.P)) <= 1e-9
    ekf = Ekf(config, backend="compiled")
    xs = np.array([ekf.step(t, ms).x for t, ms in ticks])
    np.testing.assert_array_equal(xs, compiled.x)


def test_the_robust_weights_are_the_kernels_functions():
    # huber: 1 inside k, k/u outside; cauchy: 1 / (1 + (u/k)^2); both backends' functions
    for loss, code in (("huber", kernels.LOSS_HUBER), ("cauchy", kernels.LOSS_CAUCHY)):
        for u in (0.0, 0.5, 1.345, 2.0, 10.0):
            k = 1.345
            expected = (1.0 if u <= k else k / u) if loss == "huber" else 1.0 / (1.0 + (u / k) ** 2)
            assert kernels.robust_weight(code, k, u) == pytest.approx(expected, rel=1e-15)
            assert ekf_reference.robust_weight(loss, k, u) == pytest.approx(expected, rel=1e-15)
