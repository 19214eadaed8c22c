"""SIGTERM and kill -9 of a real ``locbench`` with worker processes: exit 143 and a clean folder, no worker left.

Each test starts ``locbench sweep --workers 2`` or ``locbench compare --workers 2`` as a real process on work
long enough to be interrupted, waits (bounded by a timeout, never timed) until two workers exist, signals the
parent alone, and checks: SIGTERM gives exit 143 with the one line "terminated", no staging folder and no
output set left, and every worker gone; a SIGKILL of the parent (which cannot clean up) still leaves no worker
running, because each worker notices its parent's death.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from tests.data_paths import REPO

START_TIMEOUT_S = 240.0  # imports and the first logs on a busy shared machine
EXIT_TIMEOUT_S = 90.0
POLL_S = 0.2

# long enough that the workers are still busy when the signal comes (the test never waits for the end)
LONG_SWEEP = {"name": "long", "duration_s": 400, "seeds": [0, 1, 2, 3], "logs": ["sim"],
              "scenarios": ["e3_total_outage"], "estimators": ["ekf"], "calibration": [True, False]}


def children(pid: int) -> set[int]:
    """The live child processes of pid (from /proc)."""
    out: set[int] = set()
    try:
        tasks = os.listdir(f"/proc/{pid}/task")
    except FileNotFoundError:
        return out
    for tid in tasks:
        try:
            out.update(int(c) for c in Path(f"/proc/{pid}/task/{tid}/children").read_text().split())
        except (FileNotFoundError, ProcessLookupError):
            pass
    return {c for c in out if alive(c)}


def alive(pid: int) -> bool:
    """Whether pid runs (a zombie waiting for a reaper is not running)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return False
    return stat.rsplit(")", 1)[1].split()[0] not in ("Z", "X")


def is_worker(pid: int) -> bool:
    try:
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes()
    except (FileNotFoundError, ProcessLookupError):
        return False
    return b"resource_tracker" not in cmdline


def start(args: list[str], cwd: Path) -> tuple[subprocess.Popen, set[int]]:
    """Start locbench with args; return it and its worker processes once there are two of them."""
    if not Path("/proc/self/task").is_dir():
        pytest.skip("needs /proc to find the worker processes")
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen([sys.executable, "-m", "compare.cli", *args], cwd=cwd, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    for _ in range(int(START_TIMEOUT_S / POLL_S)):  # a generous bound on polls, not a timing assertion
        workers = {c for c in children(proc.pid) if is_worker(c)}
        if len(workers) >= 2:
            return proc, workers | children(proc.pid)
        if proc.poll() is not None:
            pytest.fail(f"locbench ended before its workers started: {proc.returncode}\n{proc.stderr.read()}")
        time.sleep(POLL_S)
    proc.kill()
    proc.wait()
    pytest.fail("the workers did not start in time")


def wait_gone(pids: set[int]) -> set[int]:
    """The pids still running after EXIT_TIMEOUT_S (polled); those are killed, so a failing test leaves none."""
    for _ in range(int(EXIT_TIMEOUT_S / POLL_S)):
        if not any(alive(p) for p in pids):
            return set()
        time.sleep(POLL_S)
    left = {p for p in pids if alive(p)}
    for p in left:
        os.kill(p, signal.SIGKILL)
    return left


def finish(proc: subprocess.Popen) -> tuple[int, str]:
    try:
        _, err = proc.communicate(timeout=EXIT_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        pytest.fail("locbench did not exit after the signal")
    return proc.returncode, err


def sweep_args(tmp_path: Path) -> tuple[list[str], Path]:
    spec = tmp_path / "long.yaml"
    spec.write_text(yaml.safe_dump(LONG_SWEEP))
    out = tmp_path / "out"
    return ["sweep", str(spec), "--workers", "2", "-o", str(out), "--quiet", "--no-figures"], out


def compare_args(tmp_path: Path) -> tuple[list[str], Path]:
    out = tmp_path / "out"
    return ["compare", "sim:0", "sim:1", "--estimators", "ekf", "--calibration", "both", "--workers", "2",
            "--no-figures", "--quiet", "-o", str(out)], out


def leftovers(out: Path) -> list[str]:
    """locbench's bookkeeping entries in the output folder (staging folders, generations, links)."""
    return sorted(p.name for p in out.iterdir() if p.name.startswith(".locbench-")) if out.is_dir() else []


@pytest.mark.parametrize("command", [sweep_args, compare_args], ids=["sweep", "compare"])
def test_sigterm_stops_the_workers_and_exits_143(tmp_path, command):
    args, out = command(tmp_path)
    proc, workers = start(args, tmp_path)
    proc.send_signal(signal.SIGTERM)
    code, err = finish(proc)
    assert code == 143, err
    assert err.strip().splitlines()[-1] == "terminated"
    assert "Traceback" not in err
    assert not wait_gone(workers)
    assert leftovers(out) == []
    assert not (out / "results.json").exists()


@pytest.mark.parametrize("command", [sweep_args, compare_args], ids=["sweep", "compare"])
def test_no_worker_outlives_a_parent_killed_with_sigkill(tmp_path, command):
    args, _ = command(tmp_path)
    proc, workers = start(args, tmp_path)
    proc.kill()
    proc.wait(timeout=EXIT_TIMEOUT_S)
    proc.stderr.close()
    assert not wait_gone(workers), "a worker outlived its parent"
