"""Compile time is never inside a step statistic: on a cold numba cache, every compile of every estimator
happens before the timed loop, even when the log's first absolute fix comes after the warm-up ticks.

The check reads the run's recorded structure, not a clock: a fresh process with an empty NUMBA_CACHE_DIR
counts numba's compile events, and a tick observer (called after each timed ``step``) notes any tick during
which one happened.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
ESTIMATORS = ("ekf", "smoother", "smoother-batch", "dead-reckoning", "generic-ekf")

PROBE = r"""
import json, sys
from numba.core import event
from compare.estimators import make_estimator
from compare.harness.runner import WARMUP_TICKS, run_estimator, tick_schedule
from compare.io.config import load_robot_config
from tests.synthetic import synthetic_log

class Compiles(event.Listener):
    count = 0
    def on_start(self, ev):
        pass
    def on_end(self, ev):
        Compiles.count += 1

event.register("numba:compile", Compiles())

class Watch:
    def start(self, estimator, ticks):
        self.at_start, self.seen, self.timed = Compiles.count, Compiles.count, []
    def tick(self, k, tick, estimate, step_ns):
        if Compiles.count != self.seen:
            self.timed.append(k)
            self.seen = Compiles.count

robot = load_robot_config()
# no absolute fix for the first 3 s (180 ticks at 60 Hz, past the runner's warm-up ticks): nothing that
# waits for one has called a kernel when the warm-up ticks end
log = synthetic_log(robot, duration_s=6.0, outage=(0.0, 3.0))
ticks = tick_schedule(log, robot.estimator.rate_hz)
out = {"warmup_ticks": WARMUP_TICKS, "ticks": len(ticks)}
for name in sys.argv[1].split(","):
    before = Compiles.count
    watch = Watch()
    run = run_estimator(make_estimator(name, robot), log, ticks, observer=watch)
    out[name] = {"compiles_before_timing": watch.at_start - before, "ticks_with_compiles": watch.timed,
                 "steps_timed": int(run.step_ns.size), "warmup_recorded": run.warmup_s is not None}
print(json.dumps(out))
"""


@pytest.mark.slow
def test_no_compile_inside_the_timed_steps_on_a_cold_cache(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba_cache"), PYTHONPATH=str(ROOT))
    done = subprocess.run([sys.executable, "-c", PROBE, ",".join(ESTIMATORS)], cwd=ROOT, env=env,
                          capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr[-3000:]
    result = json.loads(done.stdout.strip().splitlines()[-1])
    assert result["ticks"] > 3 * result["warmup_ticks"]
    for name in ESTIMATORS:
        r = result[name]
        assert r["ticks_with_compiles"] == [], f"{name} compiled inside timed ticks {r['ticks_with_compiles']}"
        assert r["steps_timed"] == result["ticks"] and r["warmup_recorded"], name
    # the cache was cold: the compiled estimators did compile, and all of it before their clocks started
    assert result["ekf"]["compiles_before_timing"] > 0
    assert result["smoother"]["compiles_before_timing"] > 0
