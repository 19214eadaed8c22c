"""The EKF guards itself (issue 14): absurd input raises, non-finite input is dropped and counted, a
non-finite estimate is never returned, and a huge tick needs memory linear in its size.

The rules are ``fusion.plausibility``'s, shared with the smoother: the EKF
must raise exactly where ``InputGuard.check`` raises, and drop exactly what
it reports as non-finite, on both backends and both paths.
"""

from __future__ import annotations

import math
import re
from dataclasses import replace

import numpy as np
import pytest

from compare.io.config import load_robot_config
from fusion import Measurement
from fusion import _ekf_kernels as kernels
from fusion.ekf import Ekf
from fusion.errors import ConfigError, EstimatorError
from fusion.plausibility import DEFAULT_MAGNITUDE_LIMITS, InputGuard, MagnitudeLimits

CONFIG = load_robot_config()
BACKENDS = ("compiled", "numpy")
PATHS = ("step", "run_ticks")


def start_ticks():
    """Two ticks that initialize the filter (map pose) and one ordinary tick."""
    return [
        (0.0, [Measurement(0.0, "map_pose", np.array([1.0, 2.0, 0.3])), Measurement(0.0, "encoders", np.ones(2))]),
        (1 / 60, [Measurement(1 / 60, "encoders", np.ones(2)), Measurement(1 / 60, "gyro", np.zeros(1))]),
        (2 / 60, [Measurement(2 / 60, "encoders", np.ones(2)), Measurement(2 / 60, "gnss", np.array([1.3, 2.1]))]),
    ]


T_BAD = 3 / 60

# (what, measurement) that must raise, naming the source and the time
ABSURD = {
    "wheel speed 1e6 rad/s": Measurement(T_BAD, "encoders", np.array([1e6, 1.0])),
    "wheel speed 1e308 rad/s": Measurement(T_BAD, "encoders", np.array([1.0, 1e308])),
    "yaw rate 1e3 rad/s": Measurement(T_BAD, "gyro", np.array([1e3])),
    "gnss 1e8 m": Measurement(T_BAD, "gnss", np.array([1e8, 0.0])),
    "latitude as metres times 1e6": Measurement(T_BAD, "gnss", np.array([0.0, -4.1e7])),
    "pose yaw 1e5 rad": Measurement(T_BAD, "map_pose", np.array([1.0, 2.0, 1e5])),
    "covariance not symmetric": Measurement(T_BAD, "gnss", np.array([1.3, 2.1]), np.array([[1e-4, 5e-5], [0.0, 1e-4]])),
    "covariance not positive definite": Measurement(T_BAD, "gnss", np.array([1.3, 2.1]),
                                                    np.array([[1e-4, 2e-4], [2e-4, 1e-4]])),
    "covariance zero": Measurement(T_BAD, "gnss", np.array([1.3, 2.1]), np.zeros((2, 2))),
    "covariance singular": Measurement(T_BAD, "gnss", np.array([1.3, 2.1]), np.diag([1e-4, 0.0])),
    "stamp nan": Measurement(math.nan, "gyro", np.zeros(1)),
    "stamp inf": Measurement(math.inf, "encoders", np.ones(2)),
    "arrival nan": Measurement(T_BAD, "gyro", np.zeros(1), t_arrival=math.nan),
}

# (what, measurement) that are dropped and counted as non-finite
NON_FINITE = {
    "value nan": Measurement(T_BAD, "encoders", np.array([np.nan, 1.0])),
    "value inf": Measurement(T_BAD, "gnss", np.array([np.inf, 0.0])),
    "covariance nan": Measurement(T_BAD, "gnss", np.array([1.3, 2.1]), np.array([[np.nan, 0.0], [0.0, 1e-4]])),
    "value nan with a nan stamp": Measurement(math.nan, "gyro", np.array([np.nan])),
}


def run_until_bad(backend, path, bad):
    ticks = start_ticks() + [(T_BAD, [Measurement(T_BAD, "encoders", np.ones(2)), bad])]
    ekf = Ekf(CONFIG, backend=backend)
    if path == "run_ticks":
        return ekf, ekf.run_ticks(ticks).x[-1]
    for t, ms in ticks:
        est = ekf.step(t, ms)
    return ekf, est.x


@pytest.mark.parametrize("path", PATHS)
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("case", list(ABSURD))
def test_absurd_input_raises_naming_the_source_and_time(backend, path, case):
    bad = ABSURD[case]
    with pytest.raises(EstimatorError, match=rf"ekf: source '{bad.source}'") as info:
        run_until_bad(backend, path, bad)
    message = str(info.value)
    assert "\n" not in message
    if "stamp" not in case and "arrival" not in case:
        assert f"t={T_BAD:.6f}" in message
    # the rule is the shared one
    with pytest.raises(EstimatorError):
        InputGuard("ekf", {n: s.model for n, s in CONFIG.sources.items()}).check(bad)


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_refused_tick_changes_nothing_and_the_filter_goes_on(backend):
    ekf = Ekf(CONFIG, backend=backend)
    twin = Ekf(CONFIG, backend=backend)
    for t, ms in start_ticks():
        ekf.step(t, ms)
        twin.step(t, ms)
    x, P = ekf.x, ekf.P
    with pytest.raises(EstimatorError):
        ekf.step(T_BAD, [Measurement(T_BAD, "encoders", np.ones(2)), ABSURD["yaw rate 1e3 rad/s"]])
    np.testing.assert_array_equal(ekf.x, x)
    np.testing.assert_array_equal(ekf.P, P)
    good = [Measurement(T_BAD, "encoders", np.ones(2))]
    np.testing.assert_array_equal(ekf.step(T_BAD, good).x, twin.step(T_BAD, good).x)


@pytest.mark.parametrize("path", PATHS)
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("case", list(NON_FINITE))
def test_non_finite_input_is_dropped_and_counted(backend, path, case):
    bad = NON_FINITE[case]
    assert InputGuard("ekf", {n: s.model for n, s in CONFIG.sources.items()}).check(bad) is False
    ekf, x = run_until_bad(backend, path, bad)
    assert ekf.dropped == {"non-finite": 1}
    twin = Ekf(CONFIG, backend=backend)
    x_twin = twin.run_ticks(start_ticks() + [(T_BAD, [Measurement(T_BAD, "encoders", np.ones(2))])]).x[-1]
    np.testing.assert_array_equal(x, x_twin)


@pytest.mark.parametrize("backend", BACKENDS)
def test_the_limits_are_configurable(backend):
    slow = MagnitudeLimits(wheel_speed_rad_s=10.0)
    ticks = start_ticks() + [(T_BAD, [Measurement(T_BAD, "encoders", np.array([20.0, 1.0]))])]
    Ekf(CONFIG, backend=backend).run_ticks(ticks)  # 20 rad/s is fine by default
    with pytest.raises(EstimatorError, match="wheel_speed_rad_s"):
        Ekf(CONFIG, backend=backend, input_limits=slow).run_ticks(ticks)
    with pytest.raises(ConfigError, match="position_m"):
        MagnitudeLimits(position_m=-1.0)
    with pytest.raises(ConfigError, match="angle_rad"):  # a zero bound would reject every value
        MagnitudeLimits(angle_rad=0.0)
    with pytest.raises(ConfigError, match="input_limits"):
        Ekf(CONFIG, input_limits={"position_m": 1.0})
    assert DEFAULT_MAGNITUDE_LIMITS.bounds("encoders", 2)[0] == (1e3, 1e3)


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_non_finite_estimate_raises_with_the_time_and_the_filter_refuses_to_go_on(backend):
    ekf = Ekf(CONFIG, backend=backend)
    for t, ms in start_ticks():
        ekf.step(t, ms)
    with pytest.raises(EstimatorError, match=r"non-finite at t=1\.0*e\+300|non-finite at t=1000000"):
        ekf.step(1e300, [])
    with pytest.raises(EstimatorError, match="reset"):
        ekf.step(1e300 + 1.0, [])
    ekf.reset()
    for t, ms in start_ticks():
        assert np.all(np.isfinite(ekf.step(t, ms).x))


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_non_finite_tick_time_raises(backend):
    ekf = Ekf(CONFIG, backend=backend)
    for t, ms in start_ticks():
        ekf.step(t, ms)
    with pytest.raises(EstimatorError, match="finite"):
        ekf.step(math.nan, [])


# -- memory bounded by the work ------------------------------------------------------------------------


def test_the_workspace_is_linear_in_the_ticks_measurements():
    small = sum(kernels.workspace_size(1_000, 9))
    big = sum(kernels.workspace_size(100_000, 9))
    assert big < 110 * small  # linear, not quadratic
    # --rate 0.1 on a 100 Hz x 4-source log: ~4000 measurements a tick, well under 64 MiB of workspace
    assert 8 * sum(kernels.workspace_size(4_000, 9)) < 64 * 2**20


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_huge_tick_is_the_stacked_update(backend):
    """A tick of 300 measurements (chunked) equals one stacked textbook update of all of them (1e-9)."""
    rng = np.random.default_rng(3)
    ticks = start_ticks()
    ekf = Ekf(CONFIG, backend=backend)
    for t, ms in ticks:
        ekf.step(t, ms)
    x, P = ekf.x, ekf.P
    t = T_BAD
    ms = [Measurement(t, "encoders", np.ones(2) + 0.1 * rng.standard_normal(2)) for _ in range(150)]
    ms += [Measurement(t, "gnss", np.array([1.3, 2.1]) + 0.05 * rng.standard_normal(2)) for _ in range(100)]
    ms += [Measurement(t, "gyro", 0.01 * rng.standard_normal(1)) for _ in range(50)]
    est = ekf.step(t, ms)
    model = CONFIG.model
    Ts = t - ticks[-1][0]
    F = model.F(x, Ts)
    x_pred = model.f(x, Ts)
    P_pred = F @ P @ F.T + model.Q(Ts)
    src = CONFIG.sources
    H = np.vstack([src[m.source].model.H(x_pred) for m in ms])
    nu = np.concatenate([m.value - src[m.source].model.h(x_pred) for m in ms])
    from scipy.linalg import block_diag

    R = block_diag(*[src[m.source].model.R for m in ms])
    K = P_pred @ H.T @ np.linalg.inv(H @ P_pred @ H.T + R)
    K[CONFIG.frozen_states] = 0.0
    x_new = x_pred + K @ nu
    A = np.eye(x.size) - K @ H
    P_new = A @ P_pred @ A.T + K @ R @ K.T
    assert np.max(np.abs(est.x - x_new)) <= 1e-9
    assert np.max(np.abs(est.P - P_new)) <= 1e-9
    assert len(ekf.last_innovations) >= 3


def test_a_tick_of_thousands_of_measurements_runs_in_bounded_memory():
    """--rate 0.1 on a real log: a few thousand measurements per tick; the compiled tick runs, finite."""
    rng = np.random.default_rng(5)
    ticks = start_ticks()
    t = 10.0
    ms = [Measurement(t - 9.0 + 9.0 * i / 3000, "encoders", np.ones(2) + 0.05 * rng.standard_normal(2))
          for i in range(3000)]
    ms += [Measurement(t - 9.0 + 9.0 * i / 100, "gnss", np.array([1.3, 2.1]) + 0.02 * rng.standard_normal(2))
           for i in range(100)]
    ekf = Ekf(replace(CONFIG), backend="compiled", late_measurements="apply")
    run = ekf.run_ticks(ticks + [(t, ms)])
    assert np.all(np.isfinite(run.x)) and np.all(np.isfinite(run.P))


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("lead", [1, 2, 3, 4], ids=lambda n: f"after {n} ticks")
def test_a_tick_going_backwards_names_the_tick_it_follows(backend, lead):
    """run_ticks says what step says: the offending time and the previous tick's, wherever in the run it is
    (the first tick initializes on the general path, the others run in the compiled loop)."""
    ticks = (start_ticks() + [(T_BAD, [Measurement(T_BAD, "encoders", np.ones(2))])])[:lead]
    t_prev = ticks[-1][0]
    bad = (t_prev - 0.5 / 60, [Measurement(t_prev - 0.5 / 60, "encoders", np.ones(2))])
    expected = re.escape(f"({bad[0]:.6f} after {t_prev:.6f})")
    with pytest.raises(EstimatorError, match=expected):
        Ekf(CONFIG, backend=backend).run_ticks(ticks + [bad])
    stepper = Ekf(CONFIG, backend=backend)
    for t, ms in ticks:
        stepper.step(t, ms)
    with pytest.raises(EstimatorError, match=expected):
        stepper.step(*bad)
