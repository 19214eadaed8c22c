"""The paper's EKF model written with filterpy's ``ExtendedKalmanFilter``: a peer for ``locbench bench``.

filterpy is an optional dependency (``pip install 'locbench[bench]'``): this
module imports it only when a ``FilterpyEkf`` is built, so the estimator
registry (``compare.estimators``) can list it without filterpy installed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy.linalg import block_diag

from fusion.capabilities import Capabilities
from fusion.config import RobotConfig
from fusion.errors import ConfigError
from fusion.initialization import PoseInitializer, prior_state
from fusion.state import STATE_DIM, S
from fusion.types import Estimate, Measurement


def load_filterpy():
    """filterpy's ExtendedKalmanFilter class; ConfigError naming the extra to install when filterpy is missing."""
    try:
        from filterpy.kalman import ExtendedKalmanFilter
    except ImportError:
        raise ConfigError("filterpy-ekf needs filterpy: pip install 'locbench[bench]' (or pip install filterpy), "
                          "or leave filterpy-ekf out with --estimators") from None
    return ExtendedKalmanFilter


class FilterpyEkf:
    """The paper's EKF model written with ``filterpy.kalman.ExtendedKalmanFilter`` (a peer for the benchmark).

    Same shared model (``DiffDriveModel.f/F/Q``, each source's ``h/H/R`` and
    residual), same tick sequence, measurements stacked per tick, same
    initializer, Joseph-form update (filterpy's). Difference: filterpy
    cannot mask gain rows, so ticks without an absolute source correct every
    state. Implements the ``Estimator`` interface.
    """

    name = "filterpy-ekf"
    #: the paper's 8 states only (no track state); no gates or robust losses, no late-measurement policy
    capabilities = Capabilities(calibration_groups=frozenset({"radii", "bias"}))

    def __init__(self, config: RobotConfig) -> None:
        self.capabilities.check(self.name, config)
        ExtendedKalmanFilter = load_filterpy()
        self.config = config
        self.model = config.model
        self._models = {name: src.model for name, src in config.sources.items()}
        self._R = {name: m.R for name, m in self._models.items()}
        self._initializer = PoseInitializer(config)
        self._cls = ExtendedKalmanFilter
        self.reset()

    def reset(self) -> None:
        model = self.model
        kf = self._cls(dim_x=STATE_DIM, dim_z=1)
        kf.predict_x = lambda u=0: setattr(kf, "x", model.f(kf.x, kf._Ts))  # nonlinear f instead of F x
        x0, P0 = prior_state(self.config)
        kf.x, kf.P = x0, P0
        self.kf = kf
        self.t: float | None = None
        self.initialized = False
        self.initialized_at_s: float | None = None
        self._initializer.reset()

    def step(self, t: float, measurements: Sequence[Measurement]) -> Estimate:
        kf, model = self.kf, self.model
        if self.t is not None and t > self.t:
            Ts = t - self.t
            kf._Ts = Ts
            kf.F = model.F(kf.x, Ts)
            kf.Q = model.Q(Ts)
            kf.predict()
        self.t = t
        usable = [m for m in measurements if np.all(np.isfinite(m.value))]
        if not self.initialized:
            found = self._initializer.offer(t, usable)
            if found is not None:
                found.apply_to(kf.x, kf.P)
                self.initialized = True
                self.initialized_at_s = float(t)
            usable = [m for m in usable if not self._models[m.source].absolute]
        if usable:
            ms = [self._models[m.source] for m in usable]
            z = np.concatenate([np.asarray(m.value, dtype=float) for m in usable])
            R = block_diag(*[self._R[m.source] if m.covariance is None else np.asarray(m.covariance, dtype=float)
                             for m in usable])
            spans, i = [], 0
            for mm in ms:
                spans.append((mm, i, i + mm.dim))
                i += mm.dim

            def hjac(x):
                return np.vstack([mm.H(x) for mm in ms])

            def hx(x):
                return np.concatenate([mm.h(x) for mm in ms])

            def residual(a, b):
                return np.concatenate([mm.residual(a[i0:i1], b[i0:i1]) for mm, i0, i1 in spans])

            kf.update(z, hjac, hx, R=R, residual=residual)
            kf.x[S.PSI] = (kf.x[S.PSI] + math.pi) % (2 * math.pi) - math.pi
        return Estimate(t, np.array(kf.x, dtype=float).reshape(STATE_DIM), np.array(kf.P, dtype=float))
