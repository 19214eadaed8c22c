#!/usr/bin/env python
"""Curated mutation testing of the estimator internals (independent of the locbench CLI).

Each mutant is one deliberate bug: a replacement in one function of one file of
``fusion/`` or ``baselines/`` (the EKF's compiled kernels and its numpy path,
the shared model's kernels, the smoother and its gtsam graph, gating, masking,
calibration freezing, angle wrapping, marginalization, initialization, dead
reckoning, the generic EKF, alignment). For each mutant this command

1. copies the repository to a temporary folder (without .venv, .git, __pycache__),
2. applies the mutant: its anchor is a function (or class), found by name with
   ``ast``, and a piece of code in it, matched as a regex whose whitespace is
   flexible (any run of spaces and newlines between tokens, none needed
   around punctuation), so a reformatting does not break it; it fails loudly
   unless the function and then the code in it are found exactly once,
3. checks that Python imports the mutated module from the copy (not from the
   editable install), then runs the mutant's fast test files with pytest
   (the venv's python, cwd and PYTHONPATH the copy, its own NUMBA_CACHE_DIR),
   with a timeout,

and reports each mutant as killed (the tests failed), survived (they passed),
timeout or error, with the mutation score. Every curated mutant must be killed.

    python tools/mutants.py [--list] [--only NAME ...] [--jobs N] [--timeout S]

Compiling the numba kernels takes ~30 s, so each worker first compiles them
once into a seed cache for its copy's path, and each mutant gets its own copy
of that cache, less the entries of the numba modules the mutant touches (and
of those that inline them): a mutated kernel is always compiled afresh.
A baseline run of every selected test file on the unmutated copy must pass
first, or the results would mean nothing.
"""

from __future__ import annotations

import argparse
import ast
import os
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
COPY_IGNORE = (".venv", ".git", "__pycache__", ".pytest_cache", "mutants", "*.egg-info", "runs", "out")

EKF = ("tests/unit/fusion/test_ekf_unit.py", "tests/unit/fusion/test_fast_ekf.py")
EKF_LATE = ("tests/unit/fusion/test_ekf_late.py",)
EKF_ROBUST = ("tests/unit/fusion/test_ekf_robust.py",)
EKF_GUARDS = ("tests/unit/fusion/test_ekf_guards.py",)
CONFORMANCE = ("tests/conformance/test_conformance.py",)
SMOOTHER = ("tests/unit/baselines/test_smoother.py", "tests/unit/baselines/test_smoother_lagged.py")
STACKED = ("tests/unit/baselines/test_smoother_stacked.py",) + SMOOTHER
SMOOTHER_LATE = ("tests/unit/baselines/test_smoother_late.py",)
SMOOTHER_ROBUST = ("tests/unit/baselines/test_smoother_robust.py",)
LAGGED = ("tests/unit/baselines/test_smoother_lagged.py",)
GRAPH = ("tests/unit/baselines/test_gtsam_graph.py",)
GUARDS = ("tests/unit/baselines/test_estimator_guards.py",) + CONFORMANCE
REFERENCES = ("tests/unit/baselines/test_references.py",)
MODEL = ("tests/unit/fusion/test_model.py",)
ALIGNMENT = ("tests/unit/fusion/test_alignment.py",)

# the EKF's compiled kernels: a package of numba modules, each of which may compile in the others
EKF_KERNELS = "fusion/_ekf_kernels/"
EKF_KERNEL_MODULES = tuple(sorted(p.stem for p in (ROOT / EKF_KERNELS).glob("*.py")))
# numba modules, and the numba modules that compile (inline) each one's functions into their own
NUMBA_DEPENDENTS = {
    "fusion/model_kernels.py": ("model_kernels", "_smoother_kernels", *EKF_KERNEL_MODULES),
    "baselines/_smoother_kernels.py": ("_smoother_kernels",),
}


def numba_dependents(path: str) -> tuple[str, ...]:
    """The numba modules whose cache entries a change of ``path`` makes stale (their file names' stems)."""
    if path.startswith(EKF_KERNELS):
        return EKF_KERNEL_MODULES
    return NUMBA_DEPENDENTS.get(path, ())

# a script that compiles every kernel the tests use (run once per worker, into its seed cache)
WARM_UP = """
import numpy as np
from compare.io.config import load_robot_config
from fusion import Measurement
from fusion.ekf import Ekf
config = load_robot_config()
ticks = [(0.0, [Measurement(0.0, "map_pose", np.zeros(3)), Measurement(0.0, "encoders", np.ones(2))]),
         (0.1, [Measurement(0.1, "encoders", np.ones(2)), Measurement(0.1, "gyro", np.zeros(1)),
                Measurement(0.1, "gnss", np.zeros(2))])]
for t, ms in ticks:
    Ekf(config).step(t, ms)
Ekf(config).run_ticks(ticks)
for m in config.sources.values():
    m.model.h(np.ones(8)), m.model.H(np.ones(8))
config.model.f(np.ones(8), 0.1), config.model.F(np.ones(8), 0.1)
from baselines.smoother import FixedLagSmoother
smoother = FixedLagSmoother(config)
for t, ms in ticks + [(0.2, [Measurement(0.2, "encoders", np.ones(2))])]:
    smoother.step(t, ms)
"""


@dataclass(frozen=True)
class Mutant:
    """One deliberate bug: in ``function`` of ``path`` (a def or class name, dotted to name an enclosing one:
    ``Ekf.step``), replace the code ``old`` (found once, whitespace flexible: ``anchor_pattern``) by ``new``
    (re-indented to the matched line); ``tests`` must then fail."""

    name: str
    path: str
    function: str
    old: str
    new: str
    tests: tuple[str, ...]
    what: str


def _m(name, path, function, old, new, tests, what):
    return Mutant(name, path, function, old, new, tuple(tests), what)


E, SM, G = "fusion/ekf.py", "baselines/smoother.py", "baselines/gtsam_graph.py"
# the EKF's compiled kernels, one file per stage (fusion/_ekf_kernels/)
KV, KL, KRP, KP, KS, KG, KC, KJ, KR, KCO, KRE, KT = (f"fusion/_ekf_kernels/{stage}.py" for stage in (
    "validation", "late", "replay", "predict", "stack", "gain", "chunked_gain", "joseph", "robust", "correct", "records",
    "tick"))
SK = "baselines/_smoother_kernels.py"
ER, PL = "fusion/ekf_reference.py", "fusion/plausibility.py"
MK = "fusion/model_kernels.py"

MUTANTS: tuple[Mutant, ...] = (
    # -- the EKF's compiled kernels (fusion/_ekf_kernels/) ------------------------------------------------
    _m("kernel-joseph-simple-form", KJ, "joseph_covariance_n",
       "                Pn[i, j] = s + u\n", "                Pn[i, j] = AP[i, j]\n", EKF, "P = (I - K H) P instead of the Joseph form"),
    _m("kernel-joseph-without-KRK", KJ, "joseph_covariance_n", "                Pn[i, j] = s + u\n", "                Pn[i, j] = s\n",
       EKF, "Joseph form without the K R K' term"),
    _m("kernel-every-row-a-unit-row", MK, "unit_row",
       "    for k in range(n):\n        if M[i, k] != (1.0 if k == i else 0.0):\n            return False\n    return True\n",
       "    return True\n", EKF + MODEL, "every row of F taken for a unit row (its products copied)"),
    _m("kernel-nonzero-gain-row-taken-for-zero", KJ, "joseph_rows_n",
       "                if K[i, r] != 0.0:\n                    unit[i] = 0.0",
       "                if K[i, r] == 0.0:\n                    unit[i] = 0.0", EKF,
       "the Joseph products skip a row of the gain that is not zero"),
    _m("kernel-joseph-noise-term-dropped", KJ, "joseph_covariance_n",
       "if unit[i] == 0.0:",
       "if unit[i] != 0.0:", EKF,
       "the Joseph form's K R K' term dropped on the gain's nonzero rows (kept only where it is zero)"),
    _m("kernel-no-psi-wrap-after-update", KJ, "apply_gain_n", "x[2] = wrap(x[2])", "x[2] = x[2]",
       EKF, "post-update psi wrap removed"),
    _m("kernel-no-psi-wrap-without-correction", KP, "wrap_heading",
       "    if x[2] >= math.pi or x[2] < -math.pi:\n        x[2] = wrap(x[2])\n", "    pass\n", EKF,
       "psi not wrapped on a tick that fuses nothing"),
    _m("kernel-gain-rows-not-masked", KG, "masked_gain_n", "g = mask[i]", "g = 1.0",
       EKF, "every gain row corrected on every tick"),
    _m("kernel-always-relative-mask", KCO, "correct_n", "mask = masks[1] if any_absolute else masks[0]", "mask = masks[0]",
       EKF, "absolute ticks correct only the wheel speeds"),
    _m("kernel-always-absolute-mask", KCO, "correct_n", "mask = masks[1] if any_absolute else masks[0]", "mask = masks[1]",
       EKF, "relative ticks correct the pose and calibration too"),
    _m("kernel-gate-doubled", KS, "stack_n", "            if nis > gate:", "            if nis > 2.0 * gate:",
       EKF, "gate threshold twice the chi-square quantile"),
    _m("kernel-gate-S-without-R", KS, "gate_nis_n", "Sm[r, c] = s + R[r, c]", "Sm[r, c] = s",
       EKF, "gate NIS from H P H' without R"),
    _m("kernel-gated-record-not-flagged", KS, "stack_n", "rec, si, dim, np.int64(1), fresh, nu_off, S_off,",
       "rec, si, dim, np.int64(0), fresh, nu_off, S_off,", EKF, "gated innovation recorded as fused"),
    _m("kernel-S-R-doubled", KG, "add_block_noise",
       "S[b0 + r, b0 + c] += blk_R[b, r, c] / blk_w[b]", "S[b0 + r, b0 + c] += 2.0 * blk_R[b, r, c] / blk_w[b]", EKF,
       "stacked S = H P H' + 2 R"),
    _m("kernel-pose-residual-not-wrapped", KS, "linearize_n", "            nu[2] = wrap(nu[2])", "            nu[2] = nu[2]",
       EKF, "map-pose yaw residual not wrapped"),
    _m("kernel-Q-not-times-Ts", MK, "propagate_covariance", "P[i, i] += q[i] * Ts", "P[i, i] += q[i]",
       EKF + MODEL, "Q = diag(q) instead of diag(q) Ts (the shared covariance prediction)"),
    _m("kernel-predict-without-F-transpose", MK, "propagate_covariance", "                    s += tmp[i, k] * F[j, k]",
       "                    s += tmp[i, k] * (1.0 if j == k else 0.0)", EKF + MODEL,
       "P_pred = F P + Q (the shared covariance prediction)"),
    _m("kernel-sample-covariance-ignored", KS, "linearize_n",
       "R[r, c] = meas_f[q, MEAS_COV + 3 * r + c] if has_cov else sources[si, SRC_R + 3 * r + c]",
       "R[r, c] = sources[si, SRC_R + 3 * r + c]", EKF, "a measurement's own covariance ignored"),
    _m("kernel-fused-nis-halved", KRE, "source_records", "nis = nis_of(Ss, k, Ls, nu_s, w)", "nis = 0.5 * nis_of(Ss, k, Ls, nu_s, w)",
       EKF, "per-source NIS of fused measurements wrong"),
    _m("kernel-replay-skips-short-predictions", KRP, "replay_n",
       "Ts = hr_t[e] - t_last", "Ts = hr_t[e] - t_last if hr_t[e] - t_last > 0.02 else 0.0", EKF_LATE,
       "a replay re-runs the remembered ticks without their predictions"),
    # late measurements, robust weights, guards (the compiled tick)
    _m("kernel-replay-row-out-of-stamp-order", KL, "insert_row",
       "while at > hr_lo[e] and ms_f[at - 1, MEAS_T] > s_q:", "while at > hr_lo[e] and ms_f[at - 2, MEAS_T] > s_q:", EKF_LATE,
       "a replayed row inserted one row off its stamp's place among the stored tick's rows"),
    _m("kernel-late-never-detected", KL, "classify_late",
       "if meas_src[q] >= 0 and meas_f[q, MEAS_T] <= t_prev:", "if meas_src[q] >= 0 and meas_f[q, MEAS_T] <= t_prev - 1e9:", EKF_LATE,
       "late measurements taken as current under drop and replay"),
    _m("kernel-replay-rolls-back-too-little", KRP, "replay_n",
       "e0 = (head + first_target - 1) % hr_cap", "e0 = (head + first_target) % hr_cap", EKF_LATE,
       "a replay starts from the posterior of the tick it re-runs"),
    _m("kernel-replay-ignores-history-length", KL, "replayable",
       "return history and t - s_q <= history_s and count > 0", "return history and count > 0", EKF_LATE,
       "measurements older than history_s are replayed"),
    _m("kernel-drop-policy-fuses", KL, "place_late",
       "ibuf[I_C_LATE_DROPPED] += 1\n    meas_src[q] = -1", "ibuf[I_C_LATE_DROPPED] += 1", EKF_LATE,
       "drop counts late measurements but fuses them"),
    _m("kernel-huber-weight-one", KR, "robust_weight", "        return 1.0 if u <= k else k / u\n", "        return 1.0\n",
       EKF_ROBUST, "huber never down-weights"),
    _m("kernel-cauchy-weight-squared-wrong", KR, "robust_weight", "return 1.0 / (1.0 + (u / k) * (u / k))", "return 1.0 / (1.0 + (u / k))",
       EKF_ROBUST, "cauchy weight 1 / (1 + u/k)"),
    _m("kernel-irls-one-update", KCO, "correct_n", "                if delta <= IRLS_WEIGHT_TOL or it == IRLS_MAX_ITERATIONS - 1:",
       "                if True:", EKF_ROBUST, "the reweighted update stops after the plain one"),
    _m("kernel-robust-weight-not-applied", KG, "add_block_noise",
       "+= blk_R[b, r, c] / blk_w[b]", "+= blk_R[b, r, c]", EKF_ROBUST, "the weights never inflate R in S"),
    _m("kernel-absurd-value-accepted", KV, "check_rows", "if abs(meas_f[q, MEAS_VAL + r]) > sources[si, SRC_LIM + r]:", "if False:",
       EKF_GUARDS, "values beyond the plausible bounds are fused"),
    _m("kernel-covariance-definiteness-unchecked", KV, "check_covariance", "if not cholesky(C, dim, L):", "if False:",
       EKF_GUARDS, "an indefinite covariance is fused"),
    _m("kernel-nonfinite-stamp-accepted", KV, "check_rows", "        if not math.isfinite(meas_f[q, MEAS_T]):\n            out[2] = 0",
       "        if False:\n            out[2] = 0", EKF_GUARDS, "a NaN stamp is taken"),
    _m("kernel-nonfinite-estimate-returned", KT, "tick_n",
       "if not all_finite(x, P):", "if False:", EKF_GUARDS, "a non-finite estimate is returned"),
    _m("kernel-chunks-forget-earlier-gains", KC, "fold_chunk_gain_n", "if a > 0:", "if False:", EKF_GUARDS,
       "a chunked tick does not correct the earlier chunks' gains"),
    # -- the shared model's kernels (fusion/model_kernels.py) -------------------------------------------
    _m("model-transition-cos-sin-swapped", MK, "_layout_transition.transition",
       "out[0] = x[0] + v * math.cos(x[2]) * Ts", "out[0] = x[0] + v * math.sin(x[2]) * Ts", MODEL + EKF, "X advances with sin(psi)"),
    _m("model-jacobian-sign", MK, "_layout_transition_jacobian.transition_jacobian", "J[0, 2] = -v * s * Ts",
       "J[0, 2] = v * s * Ts", MODEL, "dX/dpsi sign"),
    _m("model-gyro-without-bias", MK, "_layout_measure.measure", "z_hat[0] = (x[3] * x[5] - x[4] * x[6]) / T + x[7]",
       "z_hat[0] = (x[3] * x[5] - x[4] * x[6]) / T", MODEL, "gyro model without the bias"),
    _m("model-lever-arm-sign", MK, "_layout_measure.measure", "z_hat[0] = x[0] + d * math.cos(a)", "z_hat[0] = x[0] - d * math.cos(a)",
       MODEL, "GNSS lever arm subtracted"),
    _m("model-wrap-is-identity", MK, "wrap", "    return (a + math.pi) % TWO_PI - math.pi", "    return a",
       EKF, "the compiled wrap does nothing"),
    _m("model-symmetrized-keeps-one-triangle", MK, "symmetrized", "            out[i, j] = 0.5 * (P[i, j] + P[j, i])\n",
       "            out[i, j] = P[max(i, j), min(i, j)]\n", MODEL + STACKED,
       "the estimators' symmetrization copies the lower triangle instead of averaging"),
    # -- the EKF's numpy path and its set-up (fusion/ekf.py) ---------------------------------------------
    _m("numpy-joseph-simple-form", ER, "update", "P_new = A @ P_pred @ A.T + KRK", "P_new = A @ P_pred",
       EKF, "P = (I - K H) P instead of the Joseph form"),
    _m("numpy-no-psi-wrap-after-update", ER, "update",
       "    x[S.PSI] = (x[S.PSI] + math.pi) % (2 * math.pi) - math.pi\n    A = np.eye",
       "    A = np.eye", EKF, "post-update psi wrap removed"),
    _m("numpy-no-psi-wrap-without-correction", ER, "correct", "        if not -math.pi <= x[S.PSI] < math.pi:", "        if False:",
       EKF, "psi not wrapped on a tick that fuses nothing"),
    _m("numpy-gain-rows-not-masked", ER, "update", "        K *= mask[:, None]\n",
       "", EKF, "every gain row corrected on every tick"),
    _m("numpy-masks-swapped", ER, "correct", "mask = masks[1] if any_absolute else masks[0]",
       "mask = masks[0] if any_absolute else masks[1]", EKF, "relative and absolute masks swapped"),
    _m("numpy-gate-S-without-R", ER, "correct", "            S_m = H @ P @ H.T + R\n", "            S_m = H @ P @ H.T\n",
       EKF, "gate NIS from H P H' without R"),
    _m("numpy-sample-covariance-ignored", E, "_InRow.R",
       "        return self.R_default if self.R_given is None else self.R_given",
       "        return self.R_default", EKF, "a measurement's own covariance ignored"),
    _m("step-accepts-nan-covariance", PL, "InputGuard.check",
       "if not all(map(math.isfinite, values)) or (cov is not None and not np.isfinite(cov).all()):",
       "if not all(map(math.isfinite, values)):", EKF, "a NaN covariance is fused (numpy step)"),
    _m("run-ticks-accepts-nan-covariance", KV, "row_finite",
       "                finite = finite and math.isfinite(meas_f[q, MEAS_COV + 3 * r + c])\n",
       "                pass\n", EKF, "a NaN covariance is fused (compiled)"),
    _m("numpy-replay-rolls-back-too-little", ER, "ReferenceCore.tick", "                start = self.history[first_target - 1]",
       "                start = self.history[first_target]", EKF_LATE, "a replay starts from the posterior of the tick it re-runs"),
    _m("numpy-drop-policy-fuses", ER, "ReferenceCore.tick",
       "                    self.late[\"dropped\"] += 1\n                    continue\n",
       "                    self.late[\"dropped\"] += 1\n", EKF_LATE, "drop counts late measurements but fuses them"),
    _m("numpy-huber-weight-one", ER, "robust_weight", "        return 1.0 if u <= k else k / u\n", "        return 1.0\n",
       EKF_ROBUST, "huber never down-weights (numpy)"),
    _m("plausibility-absurd-value-accepted", PL, "InputGuard.check", "            if abs(v) > bound:", "            if False:",
       GUARDS + EKF_GUARDS, "values beyond the plausible bounds are fused (numpy path, smoother)"),
    _m("plausibility-indefinite-covariance-accepted", PL, "covariance_problem", "        np.linalg.cholesky(cov)\n", "        pass\n",
       GUARDS + EKF_GUARDS, "an indefinite covariance is fused (numpy path, smoother)"),
    _m("step-value-size-unchecked", E, "Ekf.step", "if len(b) != nbytes or (ta is not None", "if (ta is not None", EKF,
       "the online step's fast packing takes a value of another size"),
    _m("step-value-ndim-unchecked", E, "Ekf.step", "v.dtype is not f8 or v.ndim != 1:", "v.dtype is not f8 or v.ndim < 1:", EKF,
       "the online step's fast packing takes a (1, d) value for a (d,) one"),
    _m("step-covariance-flag-lost", E, "Ekf.step",
       "                    add(head(row, 1.0, m.t))\n", "                    add(head(row, 0.0, m.t))\n", EKF,
       "the online step packs a sample's covariance without saying so"),
    _m("calibration-rows-not-frozen", E, "_row_mask", "    mask[frozen] = 0.0\n    return mask",
       "    return mask", EKF, "calibration off still corrects radii and bias"),
    _m("gate-with-one-dof", E, "Ekf.__init__", "else None,\n                                             src.model.dim)",
       "else None,\n                                             1)",
       EKF, "chi-square quantile of 1 dof for every source"),
    _m("absolute-fused-before-initialization", E, "Ekf._step_before_initialization",
       "        relative = [r for r in rows if not self._models[r.source].absolute]", "        relative = rows", EKF,
       "the initializing fix is fused again"),
    _m("late-boundary-before-initialization", E, "Ekf._step_before_initialization", "            late = [r for r in rows if r.t <= self.t]",
       "            late = [r for r in rows if r.t < self.t]", EKF_LATE,
       "before initialization a sample stamped at the previous tick is taken as on time"),
    _m("run-ticks-error-names-wrong-previous-tick", E, "Ekf._run_compiled", "                prev = tt[kk - 1] if kk > 0 else",
       "                prev = tt[kk - 1] if kk > 1 else", EKF_GUARDS,
       "run_ticks' backwards-time error names the tick before the compiled loop"),
    # -- configuration and initialization shared by every estimator ---------------------------------------
    _m("calibration-off-keeps-Q", "fusion/config.py", "RobotConfig.model",
       "noise = replace(noise, **{_STATE_NAME[i]: 0.0 for g in frozen for i in CALIBRATION_GROUPS[g]})", "noise = noise",
       EKF, "calibration off: radii and bias still random walks"),
    _m("calibration-off-prior-not-tiny", "fusion/initialization.py", "prior_state",
       "    sigma[config.frozen_states] = FROZEN_CALIBRATION_SIGMA\n", "    pass\n", EKF,
       "calibration off: the configured calibration prior"),
    _m("initializer-ignores-reversing", "fusion/initialization.py", "PoseInitializer._offer_fix",
       "            heading += math.pi", "            heading += 0.0", EKF, "GNSS heading wrong when reversing"),
    _m("initializer-ignores-lever-arm", "fusion/initialization.py", "PoseInitializer._offer_fix",
       "        xy = p - model.antenna_offset(heading)", "        xy = p", EKF, "initial position is the antenna's"),
    _m("initial-pose-keeps-cross-covariances", "fusion/initialization.py", "InitialPose.apply_to",
       "        P[POSE, :] = 0.0\n        P[:, POSE] = 0.0\n", "", EKF, "initial pose keeps the prior's cross-covariances"),
    # -- the fixed-lag smoother (baselines/smoother.py, baselines/gtsam_graph.py) ---------------------------
    _m("smoother-keeps-no-marginalized-state", SM, "FixedLagSmoother._commit",
       "            self._smoothed_t += self._live_t[: len(leaving)]\n"
       "            self._smoothed_x += [graph.estimate(i) for i in leaving]\n",
       "            pass\n", SMOOTHER, "states leaving the window are not kept"),
    _m("smoother-never-marginalizes", G, "FixedLagGraph.__init__", "self._smoother = gtsam.IncrementalFixedLagSmoother(self.lag_s, isam)",
       "self._smoother = gtsam.IncrementalFixedLagSmoother(1e9, isam)", SMOOTHER, "gtsam keeps every state"),
    _m("graph-forgets-no-timestamp", G, "FixedLagGraph.update",
       "        while live and live[0][1] < horizon:\n            live.popleft()\n", "", SMOOTHER,
       "marginalized states still counted as live"),
    _m("smoother-motion-psi-not-wrapped", SK, "_motion_rows", "        e[2] = _wrap(e[2])\n", "", STACKED,
       "motion residual's psi not wrapped (compiled)"),
    _m("numpy-motion-psi-not-wrapped", SM, "StackedError._numpy", "            d[_PSI] = _wrap(d[_PSI])\n", "", STACKED,
       "motion residual's psi not wrapped (numpy reference)"),
    _m("smoother-motion-jacobian-sign", SK, "_motion_rows", "J0[a, b] = -Jc[motion_steps, a, b]", "J0[a, b] = Jc[motion_steps, a, b]",
       STACKED, "motion Jacobian +F (compiled)"),
    _m("numpy-motion-jacobian-sign", SM, "StackedError._numpy", "np.negative(F, out=Js[0][:n])", "Js[0][:n] = F", STACKED,
       "motion Jacobian +F (numpy reference)"),
    _m("smoother-measurement-sign", SK, "_item_rows", "            e[row + c] = -res\n", "            e[row + c] = res\n", STACKED,
       "measurement error z - h instead of h - z (compiled)"),
    _m("numpy-measurement-sign", SM, "StackedError._numpy",
       "e[base + a : base + b] = -r.reshape(-1)", "e[base + a : base + b] = r.reshape(-1)", STACKED,
       "measurement error z - h instead of h - z (numpy reference)"),
    _m("smoother-measurement-angle-not-wrapped", SK, "_item_rows", "                res = _wrap(res)\n", "                pass\n",
       STACKED, "map-pose yaw residual not wrapped (compiled)"),
    _m("smoother-whitening-of-error-skipped", SK, "_item_rows", "acc += floats[fb + ITEM_W + 3 * a + k] * e[row + k]",
       "acc += (1.0 if a == k else 0.0) * e[row + k]", STACKED, "a full-covariance sample's error not whitened"),
    _m("smoother-prior-psi-not-wrapped", SM, "prior_error.error", "        e = xs[0] - x0\n        e[_PSI] = _wrap(e[_PSI])\n",
       "        e = xs[0] - x0\n", SMOOTHER, "prior residual's psi not wrapped"),
    _m("smoother-no-pin", SM, "FixedLagSmoother._packed_state_stack", "        if self._frozen.size:\n            ints[kernels.I_PIN_SLOT]",
       "        if False:\n            ints[kernels.I_PIN_SLOT]", SMOOTHER,
       "calibration off: radii and bias not pinned (the packed state factor)"),
    _m("smoother-no-pin-reference", SM, "FixedLagSmoother._add_state",
       "pin = (1, self._frozen, self._nominal) if self._frozen.size else None", "pin = None", STACKED,
       "calibration off: radii and bias not pinned (StackedError's state factor)"),
    _m("propagator-chain-rule-order", SM, "IntervalPropagator.__call__", "F(xs[m], h) @ Js[m]", "Js[m] @ F(xs[m], h)", SMOOTHER,
       "composed Jacobian multiplied in the wrong order (numpy reference)"),
    _m("kernel-chain-rule-order", SK, "_propagate", "acc += F[a, k] * Jc[s - 1, k, b]", "acc += Jc[s - 1, a, k] * F[k, b]", STACKED,
       "composed Jacobian multiplied in the wrong order (compiled)"),
    _m("skipped-tick-measurements-not-predicted", SM, "FixedLagSmoother._add_state",
       "[(p.m, min(steps, max(0, p.steps))) for p in self._pending]", "[(p.m, 0) for p in self._pending]", SMOOTHER,
       "measurements at skipped ticks attached without the prediction"),
    _m("skipped-tick-measurements-one-tick-late", SM, "FixedLagSmoother._add_state",
       "[(p.m, min(steps, max(0, p.steps))) for p in self._pending]", "[(p.m, min(steps, max(0, p.steps + 1))) for p in self._pending]",
       SMOOTHER, "predicted one tick too far"),
    _m("smoother-motion-noise-of-one-tick", SM, "FixedLagSmoother._packed_state_stack",
       "        blocks = [self._q * Ts]\n", "        blocks = [self._q * Ts / steps]\n", SMOOTHER,
       "motion factor noise Q(Ts / N) (the packed state factor)"),
    _m("smoother-motion-noise-of-one-tick-reference", SM, "FixedLagSmoother._add_state", "motion_covariance=self._q * Ts,",
       "motion_covariance=self._q * Ts / steps,", STACKED, "motion factor noise Q(Ts / N) (StackedError's)"),
    _m("smoother-prior-covariance-scaled", SM, "FixedLagSmoother._start",
       "prior_error(x0), P0, \"prior\")", "prior_error(x0), 100.0 * P0, \"prior\")", SMOOTHER, "prior factor 100 times too weak"),
    _m("smoother-sample-covariance-ignored", SM, "FixedLagSmoother._packed_state_stack",
       "                if m.covariance is None:\n                    variances, whitened, whitening = src.variances",
       "                if True:\n                    variances, whitened, whitening = src.variances", STACKED,
       "a measurement's own covariance ignored (the packed state factor)"),
    _m("smoother-sample-covariance-ignored-reference", SM, "FixedLagSmoother._sample_R",
       "        return self._R_noise[m.source] if m.covariance is None else np.asarray(m.covariance, dtype=float)",
       "        return self._R_noise[m.source]", STACKED, "a measurement's own covariance ignored (StackedError's items)"),
    _m("smoother-causal-prediction-not-propagated", SM, "FixedLagSmoother._run_covariance",
       "            P = self.model.propagate_covariance(x, P, dt)\n            self._run_P",
       "            P = P + 0.0\n            self._run_P", SMOOTHER,
       "between states the causal covariance is held, not propagated"),
    _m("smoother-no-marginal-covariance", SM, "FixedLagSmoother._commit",
       "if self._states_since_cov >= self.covariance_every_n or index == 0:", "if index == 0:", SMOOTHER,
       "the newest state's covariance is the prediction's, never the marginal"),
    _m("smoother-ignores-guard", SM, "FixedLagSmoother.step",
       "            if check(m):\n                usable.append(m)", "            if True:\n"
       "                usable.append(m)",
       CONFORMANCE, "a NaN covariance reaches gtsam"),
    _m("smoother-output-psi-not-wrapped", SM, "FixedLagSmoother._estimate",
       "        x = self._x_state.copy()\n        x[_PSI] = _wrap(x[_PSI])\n", "        x = self._x_state.copy()\n", CONFORMANCE,
       "causal estimate's psi not wrapped"),
    _m("smoothed-psi-not-wrapped", SM, "FixedLagSmoother.smoothed_trajectory",
       "            x_arr[:, _PSI] = (x_arr[:, _PSI] + _PI) % _TWO_PI - _PI", "            pass", SMOOTHER,
       "smoothed trajectory's psi not wrapped"),
    # -- the smoother's late measurements, robust losses, gates, offline solve -----------------------------
    _m("late-attached-at-arrival", SM, "FixedLagSmoother._place", "        current = [m for m in usable if m.t > t_previous]\n",
       "        current = list(usable)\n", SMOOTHER_LATE, "late samples fused at their arrival tick, not at their stamp"),
    _m("late-stamp-tick-off-by-one", SM, "FixedLagSmoother._stamp_tick", "return self._tick_base + bisect.bisect_left(times, stamp)",
       "return self._tick_base + bisect.bisect_left(times, stamp) + 1", SMOOTHER_LATE, "a late sample placed one tick late"),
    _m("late-too-old-not-counted", SM, "FixedLagSmoother._place_late", "                self._drop(f\"too-old:{m.source}\")\n",
       "                pass\n", SMOOTHER_LATE, "too-old samples dropped silently"),
    _m("late-drop-policy-applies", SM, "FixedLagSmoother._place_late",
       "        if policy == \"drop\":", "        if policy == \"dropped\":", SMOOTHER_LATE, "the drop policy fuses late samples"),
    _m("robust-loss-ignored", G, "_NoiseCache.get",
       "                model = gtsam.noiseModel.Robust.Create(_m_estimator(*robust), model)\n", "                pass\n", SMOOTHER_ROBUST,
       "huber / cauchy silently least squares"),
    _m("robust-huber-is-cauchy", G, "_m_estimator", "        return gtsam.noiseModel.mEstimator.Huber.Create(float(k))",
       "        return gtsam.noiseModel.mEstimator.Cauchy.Create(float(k))", SMOOTHER_ROBUST, "huber builds a cauchy kernel"),
    _m("gate-S-without-R", SM, "FixedLagSmoother._test",
       "        S_m = H @ P_pred @ H.T + R\n", "        S_m = H @ P_pred @ H.T\n", SMOOTHER_ROBUST,
       "smoother gate NIS from H P H' without R"),
    _m("gate-never-rejects", SM, "FixedLagSmoother._test",
       "        gated = gate is not None and nis > gate\n", "        gated = False\n", SMOOTHER_ROBUST,
       "the smoother's gate rejects nothing"),
    _m("gate-with-one-dof-smoother", SM, "FixedLagSmoother._set_sources", "float(chi2.ppf(loss.probability, src.model.dim))",
       "float(chi2.ppf(loss.probability, 1))", SMOOTHER_ROBUST, "smoother gate quantile of 1 dof for every source"),
    _m("offline-not-solved", G, "FixedLagGraph.solve_all",
       "            result = gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()", "            result = values", LAGGED,
       "the offline optimum is its starting point"),
    _m("noise-correlation-dropped", G, "_NoiseCache.get", "            elif not np.any(cov - np.diag(np.diag(cov))):",
       "            elif np.any(cov - np.diag(np.diag(cov))):", GRAPH,
       "a correlated covariance whitened by its diagonal alone (and a diagonal one as full)"),
    _m("graph-stats-callbacks-counted-twice", G, "_custom_factor",
       "                jacobians[0] = _asked(Js)[0]\n            if stats is not None:\n"
       "                stats.callback_ns += clock() - start\n                stats.callbacks += 1",
       "                jacobians[0] = _asked(Js)[0]\n            if stats is not None:\n"
       "                stats.callback_ns += clock() - start\n                stats.callbacks += 2", GRAPH,
       "a one-state factor's callback counted twice in GraphStats"),
    _m("smoother-initializing-tick-tested-only-with-gate-and-records", SM, "FixedLagSmoother._start",
       "        relative = [m for m in usable if not self._models[m.source].absolute]\n"
       "        if self._gate or self.record_innovations:",
       "        relative = [m for m in usable if not self._models[m.source].absolute]\n"
       "        if self._gate and self.record_innovations:", SMOOTHER_ROBUST,
       "the initializing tick's relative samples neither gated (no records asked) nor recorded (no gate)"),
    _m("stacked-whitening-rows-of-later-samples", SM, "StackedError._numpy_groups",
       "whiten.append((offset + q * m, offset + (q + 1) * m, W))", "whiten.append((offset - q * m, offset + (q + 1) * m, W))", STACKED,
       "a group's second full-covariance sample whitened over the wrong rows (the numpy stack)"),
    _m("smoother-zero-relinearize-threshold-accepted", SM, "FixedLagSmoother._relinearize_thresholds",
       "if threshold.shape != (n,) or np.any(threshold <= 0):", "if threshold.shape != (n,) or np.any(threshold < 0):", SMOOTHER,
       "a zero relinearization threshold accepted"),
    _m("graph-stats-queries-not-counted", G, "FixedLagGraph.marginal_covariances",
       "        self.stats.queries += len(indices)\n", "", GRAPH, "marginal covariance queries not counted in GraphStats"),
    _m("graph-stats-query-time-wrong", G, "FixedLagGraph.estimate",
       "        self.stats.query_ns += self._clock_ns() - start\n        self.stats.queries += 1\n        return x",
       "        self.stats.query_ns += self._clock_ns() + start\n        self.stats.queries += 1\n        return x",
       GRAPH, "an estimate query's time added as a clock reading"),
    # -- the references ---------------------------------------------------------------------------------
    _m("dead-reckoning-heading-from-wheels", "baselines/dead_reckoning.py", "DeadReckoning._predict",
       "if self._has_gyro and self._gyro_rate is not None:", "if False:", REFERENCES, "dead reckoning ignores the gyro"),
    _m("dead-reckoning-covariance-not-propagated", "baselines/dead_reckoning.py", "DeadReckoning._predict",
       "P = self.model.propagate_covariance(self.x, self.P, Ts)", "P = self.P + self.model.Q(Ts)", REFERENCES,
       "dead reckoning adds Q without propagating the covariance through F"),
    _m("reference-admission-ignores-guard", "baselines/admission.py", "MeasurementAdmission.admit",
       "            if not self._guard.check(m):", "            if not (self._guard.check(m) or True):", CONFORMANCE,
       "dead reckoning and the generic EKF use samples with a NaN covariance"),
    _m("dead-reckoning-drop-policy-ignored", "baselines/dead_reckoning.py", "DeadReckoning.__init__",
       "drop_late=config.estimator.late_measurements == \"drop\"", "drop_late=False", GUARDS,
       "dead reckoning ignores late_measurements: drop"),
    _m("generic-ekf-ignores-lever-arm", "baselines/generic_ekf.py", "GenericEkf._fuse",
       "p = z - model.antenna_offset(self.s[GYAW])", "p = z", REFERENCES, "generic EKF fuses the antenna position as the robot's"),
    _m("generic-ekf-yaw-residual-not-wrapped", "baselines/generic_ekf.py", "GenericEkf._update", "            nu[i] = wrap_angle(nu[i])",
       "            nu[i] = nu[i]", REFERENCES, "generic EKF's map-pose yaw residual not wrapped"),
    _m("generic-ekf-Q-not-times-dt", "baselines/generic_ekf.py", "GenericEkf._predict", "np.diag(self._q * dt)", "np.diag(self._q)",
       REFERENCES, "generic EKF Q without dt"),
    _m("generic-ekf-yaw-rate-sign", "baselines/generic_ekf.py", "cv_transition", "s_next[GYAW] += s[GR] * dt", "s_next[GYAW] -= s[GR] * dt",
       REFERENCES, "generic EKF turns the wrong way"),
    _m("generic-ekf-gate-never-rejects", "baselines/generic_ekf.py", "GenericEkf._update",
       "if gate is not None and float(nu @ np.linalg.solve(S_mat, nu)) > gate:", "if False:", GUARDS,
       "generic EKF's gate rejects nothing"),
    # -- the shared input guards (fusion/plausibility.py) -------------------------------------------------
    _m("guard-accepts-nan-covariance", PL, "InputGuard.check",
       " or (cov is not None and not np.isfinite(cov).all())", "", GUARDS + EKF_GUARDS, "a NaN covariance passes the guard"),
    _m("guard-accepts-zero-limit", PL, "MagnitudeLimits.__post_init__", "or not value > 0:", "or not value >= 0:", EKF_GUARDS,
       "an input limit of zero accepted (it would reject every value)"),
    _m("gnss-default-lever-angle", "fusion/measurements.py", "GnssModel",
       "    lever_arm_alpha_rad: float = 0.0\n    sigma_m: float = 0.02", "    lever_arm_alpha_rad: float = 1.0\n    sigma_m: float = 0.02",
       MODEL, "an omitted lever-arm angle is not straight ahead"),
    # -- frame alignment (Horn) --------------------------------------------------------------------------
    _m("horn-2d-rotation-sign", "fusion/alignment.py", "horn_align_2d", "s_sin = float(w @ (pc[:, 0] * qc[:, 1] - pc[:, 1] * qc[:, 0]))",
       "s_sin = float(w @ (pc[:, 1] * qc[:, 0] - pc[:, 0] * qc[:, 1]))", ALIGNMENT, "Horn 2-D rotates the wrong way"),
    _m("horn-2d-translation-unrotated", "fusion/alignment.py", "horn_align_2d", "    t = q_bar - R @ p_bar\n    transform = Transform2D(",
       "    t = q_bar - p_bar\n    transform = Transform2D(",
       ALIGNMENT, "Horn 2-D translation without the rotation"),
    _m("alignment-weighting-needs-target-covariances", "fusion/alignment.py", "align_sources",
       "        if association.source_cov is None and association.target_cov is None:",
       "        if association.source_cov is not None and association.target_cov is None:", ALIGNMENT,
       "weighted alignment refuses covariances on the source side only"),
)


# -- mechanics -------------------------------------------------------------------------------------------


class MutantError(RuntimeError):
    """A mutant cannot be applied (its function or its code is missing or not unique)."""


@dataclass(frozen=True)
class Outcome:
    """What the tests did with one mutant: status killed | survived | timeout | error."""

    name: str
    status: str
    seconds: float
    detail: str = ""


_TOKEN = re.compile(r"\w+|\S")


def anchor_pattern(code: str) -> re.Pattern[str]:
    """A regex matching ``code`` however it is laid out: its tokens (words, and each other character that is
    not whitespace) in order, with any whitespace (newlines too) between them, at least one space between two
    words, and no word cut at either end (``a + b`` is not found in ``aa + bb``)."""
    tokens = _TOKEN.findall(code)
    if not tokens:
        raise MutantError(f"empty anchor {code!r}")
    parts = [r"(?<!\w)" if _is_word(tokens[0]) else "", re.escape(tokens[0])]
    for before, token in zip(tokens, tokens[1:]):
        parts.append(r"\s+" if _is_word(before) and _is_word(token) else r"\s*")
        parts.append(re.escape(token))
    parts.append(r"(?!\w)" if _is_word(tokens[-1]) else "")
    return re.compile("".join(parts))


def _is_word(token: str) -> bool:
    return token[0].isalnum() or token[0] == "_"


def _definitions(tree: ast.Module) -> Iterable[tuple[tuple[str, ...], ast.AST]]:
    """(qualified name, node) of every function and class, the names of the enclosing ones first."""
    stack: list[tuple[tuple[str, ...], ast.AST]] = [((), tree)]
    while stack:
        scope, node = stack.pop()
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                name = (*scope, child.name)
                yield name, child
                stack.append((name, child))
            else:
                stack.append((scope, child))


def function_span(text: str, function: str, where: str) -> tuple[int, int]:
    """Start and end offsets in ``text`` of the one def or class named ``function`` (its last dotted parts
    the innermost names); MutantError unless exactly one matches."""
    try:
        tree = ast.parse(text)
    except SyntaxError as exc:
        raise MutantError(f"{where}: not Python ({exc})") from exc
    wanted = tuple(function.split("."))
    found = [node for name, node in _definitions(tree) if name[-len(wanted):] == wanted]
    if len(found) != 1:
        raise MutantError(f"{where}: function {function} found {len(found)} times (expected exactly once)")
    node = found[0]
    line_starts = [0]
    for line in text.splitlines(keepends=True):
        line_starts.append(line_starts[-1] + len(line))
    assert isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef))
    assert node.end_lineno is not None and node.end_col_offset is not None
    return (line_starts[node.lineno - 1] + node.col_offset,
            line_starts[node.end_lineno - 1] + node.end_col_offset)


def _reindented(new: str, indent: str) -> str:
    """``new`` for a match on a line indented by ``indent``: its first line's own indentation dropped, and each
    later line indented by ``indent`` plus (or, for a line less indented than the first, minus) its offset
    from the first line's indentation."""
    lines = new.strip("\n").split("\n")
    own = len(lines[0]) - len(lines[0].lstrip())
    later = [" " * max(0, len(indent) + len(line) - len(line.lstrip()) - own) + line.lstrip() if line.strip() else line
             for line in lines[1:]]
    return "\n".join([lines[0].lstrip()] + later)


def mutate_text(text: str, mutant: Mutant) -> str:
    """``text`` with the mutant applied; MutantError unless its function, and its code in that function's
    source, are each found exactly once."""
    where = f"mutant {mutant.name}: {mutant.path}"
    start, end = function_span(text, mutant.function, where)
    matches = list(anchor_pattern(mutant.old).finditer(text, start, end))
    if len(matches) != 1:
        raise MutantError(f"{where}: the code to replace matches {len(matches)} times in {mutant.function} "
                          f"(expected exactly once): {mutant.old!r}")
    a, b = matches[0].span()
    line = text[text.rfind("\n", 0, a) + 1 : a]
    indent = line[: len(line) - len(line.lstrip())]
    return text[:a] + _reindented(mutant.new, indent) + text[b:]


def apply_mutant(root: Path, mutant: Mutant) -> None:
    path = root / mutant.path
    if not path.is_file():
        raise MutantError(f"mutant {mutant.name}: no file {mutant.path}")
    path.write_text(mutate_text(path.read_text(), mutant))


def check_mutants(mutants: Iterable[Mutant], root: Path = ROOT) -> None:
    """Every mutant applies to the sources at ``root`` (exactly one match), leaves Python that parses, and
    names existing tests."""
    names = set()
    for mutant in mutants:
        if mutant.name in names:
            raise MutantError(f"mutant {mutant.name}: name used twice")
        names.add(mutant.name)
        if mutant.old == mutant.new:
            raise MutantError(f"mutant {mutant.name}: replacement equals the original")
        try:
            ast.parse(mutate_text((root / mutant.path).read_text(), mutant))
        except SyntaxError as exc:
            raise MutantError(f"mutant {mutant.name}: the mutated {mutant.path} is not Python ({exc})") from exc
        for test in mutant.tests:
            if not (root / test).is_file():
                raise MutantError(f"mutant {mutant.name}: no test file {test}")


def classify(returncode: int | None) -> str:
    """pytest's exit code -> status: 1 (tests failed) killed, 0 survived, None timeout, else error."""
    if returncode is None:
        return "timeout"
    return {0: "survived", 1: "killed"}.get(returncode, "error")


def mutation_score(outcomes: Sequence[Outcome]) -> float:
    """Killed (or timed out) over the mutants that ran (errors excluded); 1.0 when none ran."""
    ran = [o for o in outcomes if o.status != "error"]
    return sum(o.status in ("killed", "timeout") for o in ran) / len(ran) if ran else 1.0


def format_report(outcomes: Sequence[Outcome], mutants: Sequence[Mutant]) -> str:
    what = {m.name: m for m in mutants}
    width = max([len(o.name) for o in outcomes] + [6])
    lines = [f"{'mutant':<{width}}  {'status':<8}  {'time':>6}  what"]
    for o in outcomes:
        m = what.get(o.name)
        lines.append(f"{o.name:<{width}}  {o.status:<8}  {o.seconds:5.0f}s  {m.what if m else ''}"
                     + (f"  [{o.detail}]" if o.detail else ""))
    counts = {s: sum(o.status == s for o in outcomes) for s in ("killed", "survived", "timeout", "error")}
    lines.append("")
    lines.append(f"{len(outcomes)} mutants: {counts['killed']} killed, {counts['survived']} survived, "
                 f"{counts['timeout']} timeout, {counts['error']} errors; mutation score "
                 f"{100 * mutation_score(outcomes):.1f} %")
    survivors = [o.name for o in outcomes if o.status == "survived"]
    if survivors:
        lines.append("survived: " + ", ".join(survivors))
    return "\n".join(lines)


def default_python() -> str:
    venv = ROOT / ".venv" / "bin" / "python"
    return str(venv) if venv.is_file() else sys.executable


def copy_repository(destination: Path, source: Path = ROOT) -> Path:
    if destination.exists():
        shutil.rmtree(destination)
    shutil.copytree(source, destination, ignore=shutil.ignore_patterns(*COPY_IGNORE))
    return destination


def module_name(path: str) -> str:
    return path[: -len(".py")].replace("/", ".")


class Worker:
    """One slot: a fixed copy path (so the seed numba cache matches it) and its seed cache."""

    def __init__(self, base: Path, index: int, python: str) -> None:
        self.base = base / f"slot{index}"
        self.repo = self.base / "repo"
        self.seed = self.base / "numba-seed"
        self.python = python
        self._count = 0

    def env(self, cache: Path) -> dict[str, str]:
        env = dict(os.environ)
        env["PYTHONPATH"] = str(self.repo)
        env["NUMBA_CACHE_DIR"] = str(cache)
        env["PYTHONDONTWRITEBYTECODE"] = "1"
        env.setdefault("LOCBENCH_DATA", str(ROOT.parent / "shared" / "data"))
        env.pop("MUTANT_UNDER_TEST", None)
        return env

    def prepare(self) -> None:
        copy_repository(self.repo)
        self.seed.mkdir(parents=True, exist_ok=True)
        done = subprocess.run([self.python, "-c", WARM_UP], cwd=self.repo, env=self.env(self.seed),
                              capture_output=True, text=True)
        if done.returncode != 0:
            raise RuntimeError(f"compiling the kernels failed in {self.repo}:\n{done.stderr[-3000:]}")

    def fresh_cache(self, touched: str | None) -> Path:
        self._count += 1
        cache = self.base / f"numba-{self._count}"
        if cache.exists():
            shutil.rmtree(cache)
        shutil.copytree(self.seed, cache)
        stems = numba_dependents(touched or "")
        for f in cache.rglob("*"):
            if f.is_file() and any(f.name.startswith(stem + ".") for stem in stems):
                f.unlink()
        return cache

    def imported_from_copy(self, module: str, cache: Path) -> str | None:
        """None when ``module`` is imported from this slot's copy, else what went wrong."""
        code = f"import importlib; print(importlib.import_module({module!r}).__file__)"
        done = subprocess.run([self.python, "-c", code], cwd=self.repo, env=self.env(cache),
                              capture_output=True, text=True)
        if done.returncode != 0:
            return f"import failed: {done.stderr.strip().splitlines()[-1] if done.stderr.strip() else done.returncode}"
        where = Path(done.stdout.strip().splitlines()[-1]).resolve()
        if self.repo.resolve() not in where.parents:
            return f"{module} imported from {where}, not from the copy"
        return None

    def run_tests(self, tests: Sequence[str], cache: Path, timeout_s: float) -> tuple[int | None, str]:
        cmd = [self.python, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", "-m", "not slow", *tests]
        try:
            done = subprocess.run(cmd, cwd=self.repo, env=self.env(cache), capture_output=True, text=True,
                                  timeout=timeout_s)
        except subprocess.TimeoutExpired:
            return None, f"timeout after {timeout_s:.0f} s"
        lines = [ln for ln in done.stdout.strip().splitlines() if ln.strip()]
        failed = [ln.split(" - ")[0][len("FAILED "):] for ln in lines if ln.startswith("FAILED ")]
        if done.returncode == 1 and failed:
            return 1, f"first failure: {failed[0]}"
        return done.returncode, lines[-1] if lines else done.stderr.strip()[-200:]

    def baseline(self, tests: Sequence[str], timeout_s: float) -> Outcome:
        start = time.perf_counter()
        copy_repository(self.repo)
        cache = self.fresh_cache(None)
        problem = self.imported_from_copy("fusion.ekf", cache)
        if problem:
            return Outcome("baseline", "error", time.perf_counter() - start, problem)
        rc, detail = self.run_tests(tests, cache, timeout_s)
        shutil.rmtree(cache, ignore_errors=True)
        return Outcome("baseline", "survived" if rc == 0 else "error", time.perf_counter() - start, detail)

    def run(self, mutant: Mutant, timeout_s: float) -> Outcome:
        start = time.perf_counter()
        copy_repository(self.repo)
        apply_mutant(self.repo, mutant)
        cache = self.fresh_cache(mutant.path)
        try:
            problem = self.imported_from_copy(module_name(mutant.path), cache)
            if problem:
                return Outcome(mutant.name, "error", time.perf_counter() - start, problem)
            rc, detail = self.run_tests(mutant.tests, cache, timeout_s)
            status = classify(rc)
            return Outcome(mutant.name, status, time.perf_counter() - start, detail)
        finally:
            shutil.rmtree(cache, ignore_errors=True)


def run_mutants(mutants: Sequence[Mutant], jobs: int, timeout_s: float, python: str, log=print) -> list[Outcome]:
    check_mutants(mutants)
    jobs = max(1, min(jobs, len(mutants)))
    with tempfile.TemporaryDirectory(prefix="locbench-mutants-") as tmp:
        workers = [Worker(Path(tmp), i, python) for i in range(jobs)]
        log(f"compiling the kernels for {jobs} worker(s) ...")
        with ThreadPoolExecutor(jobs) as pool:
            list(pool.map(Worker.prepare, workers))
        tests = sorted({t for m in mutants for t in m.tests})
        log(f"baseline: {' '.join(tests)} on the unmutated copy ...")
        base = workers[0].baseline(tests, 4 * timeout_s)
        if base.status != "survived":
            raise RuntimeError(f"the tests fail on the unmutated copy ({base.detail}); fix that first")
        log(f"baseline passed in {base.seconds:.0f} s")
        free = list(workers)
        lock = threading.Lock()
        outcomes: dict[str, Outcome] = {}

        def one(mutant: Mutant) -> None:
            with lock:
                worker = free.pop()
            try:
                outcome = worker.run(mutant, timeout_s)
            finally:
                with lock:
                    free.append(worker)
            outcomes[mutant.name] = outcome
            log(f"  {outcome.status:<8} {outcome.seconds:5.0f}s  {mutant.name}  {outcome.detail}")

        with ThreadPoolExecutor(jobs) as pool:
            list(pool.map(one, mutants))
    return [outcomes[m.name] for m in mutants]


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--list", action="store_true", help="list the curated mutants and exit")
    parser.add_argument("--only", action="append", metavar="NAME", help="run only this mutant (repeatable)")
    parser.add_argument("--jobs", type=int, default=2, help="mutants run in parallel (default 2)")
    parser.add_argument("--timeout", type=float, default=600.0, help="seconds per mutant's test run (default 600)")
    parser.add_argument("--python", default=default_python(), help="the interpreter to test with (default: .venv)")
    args = parser.parse_args(argv)
    if args.list:
        try:
            check_mutants(MUTANTS)
        except MutantError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        for m in MUTANTS:
            print(f"{m.name:<44} {m.path:<28} {m.what}")
        print(f"{len(MUTANTS)} mutants")
        return 0
    mutants = list(MUTANTS)
    if args.only:
        known = {m.name for m in MUTANTS}
        unknown = [n for n in args.only if n not in known]
        if unknown:
            parser.error(f"unknown mutant(s): {', '.join(unknown)} (see --list)")
        mutants = [m for m in MUTANTS if m.name in set(args.only)]
    try:
        outcomes = run_mutants(mutants, args.jobs, args.timeout, args.python)
    except (MutantError, RuntimeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print()
    print(format_report(outcomes, mutants))
    return 0 if all(o.status == "killed" for o in outcomes) else 1


if __name__ == "__main__":
    sys.exit(main())
