#!/usr/bin/env python
"""Where the online EKF step's time goes: a sampling profile that names numba's compiled kernels.

``locbench bench`` says how long a step takes; this says where the time goes. It runs the bench's own
``ekf-online`` configuration (the default robot on the simulated log, through the runner's per-tick loop,
as ``locbench bench`` times it) under Linux ``perf record``, and reports the samples taken during the
timed runs only: the share in each compiled kernel, in the Python interpreter, in numpy and elsewhere,
and each share as microseconds of the mean tick of those runs (the runner's own loop included).

perf cannot name JIT code by itself. The profiled process therefore compiles the kernels afresh, into a
private ``NUMBA_CACHE_DIR`` (code loaded from numba's cache keeps no symbols), and then writes perf's map
file ``/tmp/perf-<pid>.map``: the address, size and name of every compiled function of locbench's
modules. The compile takes about a minute.

    python tools/kernel_profile.py [--repeats N] [--frequency HZ] [--top K] [--keep DIR]

Needs ``perf`` (linux-perf or linux-tools) allowed to sample the user's own processes
(``kernel.perf_event_paranoid`` at most 2) and ``nm`` (binutils).
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Iterable
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
# the packages whose numba dispatchers get a name in the map
PACKAGES = ("fusion", "baselines", "compare")

# -- naming numba's symbols --------------------------------------------------------------------------------

_ESCAPE = re.compile(r"_([0-9a-f]{2})")


def short_name(symbol: str) -> str:
    """A readable name for a numba symbol: ``_ZN6fusion12_ekf_kernels6update...11update_n_n8B3v98...`` ->
    ``fusion._ekf_kernels.update.update_n_n8`` (closures' ``<locals>`` scopes left out); ``cpython.`` and
    ``cfunc.`` wrappers say so. Other symbols come back as they are."""
    prefix = ""
    if symbol.startswith("cfunc."):
        prefix, symbol = "cfunc ", symbol[len("cfunc."):]
    if not symbol.startswith("_ZN"):
        return prefix + symbol
    parts, i = [], 3
    while i < len(symbol) and symbol[i].isdigit():
        j = i
        while j < len(symbol) and symbol[j].isdigit():
            j += 1
        n = int(symbol[i:j])
        parts.append(_ESCAPE.sub(lambda mo: chr(int(mo.group(1), 16)), symbol[j : j + n]))
        i = j + n
    if not parts:
        return prefix + symbol
    if parts[0] == "cpython":  # numba's wrapper that unboxes the Python arguments
        prefix, parts = prefix + "cpython wrapper of ", parts[1:]
    # a closure's scope is "outer.<locals>": keep the module and the function's own name
    kept = [p for k, p in enumerate(parts) if p != "<locals>" and not (k + 1 < len(parts) and parts[k + 1] == "<locals>")]
    return prefix + ".".join(kept)


# -- the perf map of the compiled functions -----------------------------------------------------------------


def _dispatchers(modules: Iterable) -> list:
    """Every numba dispatcher held by the modules, directly or in a module-level tuple, list or dict."""
    from numba.core.dispatcher import Dispatcher

    found, seen = [], set()

    def add(obj, depth=0):
        if isinstance(obj, Dispatcher):
            if id(obj) not in seen:
                seen.add(id(obj))
                found.append(obj)
        elif depth < 2 and isinstance(obj, (tuple, list)):
            for item in obj:
                add(item, depth + 1)
        elif depth < 2 and isinstance(obj, dict):
            for item in obj.values():
                add(item, depth + 1)

    for module in modules:
        for obj in list(vars(module).values()):
            add(obj)
    return found


def _functions_of(library, nm: str) -> list[tuple[int, int, str]]:
    """(address, size, symbol) of the functions in one compiled library, from its object code's symbol table;
    empty when the library was loaded from numba's cache (no object code kept)."""
    try:
        kind_and_object = library.serialize_using_object_code()[2]
    except Exception:  # loaded from the cache, or a numba without this method
        return []
    with tempfile.NamedTemporaryFile(suffix=".o", delete=False) as fh:
        fh.write(kind_and_object[0])
        path = fh.name
    try:
        listing = subprocess.run([nm, "-S", "--defined-only", path], capture_output=True, text=True, check=True).stdout
    finally:
        os.unlink(path)
    out = []
    for line in listing.splitlines():
        fields = line.split()
        if len(fields) == 4 and fields[2] in ("t", "T"):
            size, symbol = int(fields[1], 16), fields[3]
            try:
                address = library.get_pointer_to_function(symbol)
            except Exception:
                address = 0
            if address and size:
                out.append((address, size, symbol))
    return out


def perf_map_lines(modules: Iterable, nm: str = "nm") -> list[str]:
    """perf's map lines (``START SIZE NAME``, hex) of every function compiled in this process for the
    dispatchers of ``modules``, sorted by address."""
    rows = set()
    for dispatcher in _dispatchers(modules):
        for cres in list(dispatcher.overloads.values()):
            rows.update(_functions_of(cres.library, nm))
    return [f"{a:x} {s:x} {short_name(sym)}" for a, s, sym in sorted(rows)]


# -- the profiled run (the child process) ----------------------------------------------------------------------


def _child(marks_path: Path, repeats: int) -> int:
    sys.path.insert(0, str(REPO))
    from compare.harness.case import prepare_case, run_case
    from compare.io.config import load_robot_config
    from compare.open_log import open_log
    from compare.studies.bench import BENCH_CONFIGURATIONS
    from fusion.ekf import load_kernels

    bc = BENCH_CONFIGURATIONS["ekf-online"]
    config = load_robot_config()
    log = open_log("sim", robot_config=config)
    case = prepare_case(log, config)
    compile_s = load_kernels()
    run_case(bc.estimator, case, config, options=bc.options, score=False, innovations=False)  # warm, untimed
    modules = [m for name, m in list(sys.modules.items()) if name.split(".")[0] in PACKAGES and m is not None]
    lines = perf_map_lines(modules)
    Path(f"/tmp/perf-{os.getpid()}.map").write_text("\n".join(lines) + "\n")
    runs, windows = [], []
    for _ in range(repeats):
        # the runner collects garbage before its timed loop: a full collection of this process (the log's
        # objects) would be most of the window, so they are frozen first, outside it
        gc.collect()
        gc.freeze()
        start = time.clock_gettime(time.CLOCK_MONOTONIC)
        runs.append(run_case(bc.estimator, case, config, options=bc.options, score=False, innovations=False))
        windows.append((start, time.clock_gettime(time.CLOCK_MONOTONIC)))
    import numpy as np

    step_ns = np.concatenate([r.run.step_ns for r in runs])
    marks_path.write_text(json.dumps({
        "windows": windows, "ticks": int(step_ns.size), "compile_s": compile_s, "functions": len(lines),
        "step_p50_us": float(np.median(step_ns)) / 1e3, "step_mean_us": float(np.mean(step_ns)) / 1e3}))
    return 0


# -- reading perf's samples ------------------------------------------------------------------------------------


def classify(dso: str, symbol: str) -> tuple[str, str]:
    """(group, name) of one sample's code: a compiled kernel by its name, the others by what they are."""
    base = os.path.basename(dso.strip("()"))
    if (base.startswith("perf-") and base.endswith(".map")) or dso.startswith("[JIT]"):
        return ("compiled kernels", short_name(symbol) if symbol and symbol != "[unknown]" else "(unnamed JIT code)")
    if "libpython" in base or re.fullmatch(r"python3(\.\d+)?", base):
        return ("Python interpreter", "")
    if base.startswith("_multiarray_umath") or "numpy" in dso:
        return ("numpy", "")
    if base.startswith(("libc.", "libm.", "libc-", "libm-")):
        return ("libc / libm (malloc, memcpy, math)", "")
    if base.startswith("[kernel"):  # perf's [kernel.kallsyms]
        return ("operating system", "")
    return ("other", base)


# "IP SYMBOL+OFFSET (DSO)": the symbol may hold spaces and parentheses, the DSO (a path, "[JIT] tid N") holds neither
_SAMPLE = re.compile(r"^\s*([0-9a-f]+)\s+(.*?)\s*\(([^()]*)\)\s*$")


def tally(perf_script_lines: Iterable[str]) -> Counter:
    """Samples per (group, name) from ``perf script -F ip,sym,dso`` lines."""
    counts: Counter = Counter()
    for line in perf_script_lines:
        mo = _SAMPLE.match(line)
        if mo is None:
            continue
        symbol = mo.group(2).split("+0x")[0].strip()
        counts[classify(mo.group(3), symbol)] += 1
    return counts


def report(counts: Counter, us_per_tick: float, top: int) -> str:
    """The table: each group's share and microseconds of the mean tick, the compiled kernels one by one."""
    total = sum(counts.values())
    if not total:
        return "no samples in the timed window"
    groups: Counter = Counter()
    for (group, _), n in counts.items():
        groups[group] += n
    lines = [f"{'share':>7}  {'us/tick':>8}  where", f"{'-' * 7}  {'-' * 8}  {'-' * 40}"]
    for group, n in groups.most_common():
        lines.append(f"{100 * n / total:6.1f}%  {us_per_tick * n / total:8.2f}  {group}")
        if group == "compiled kernels":
            kernels = sorted(((n2, name) for (g, name), n2 in counts.items() if g == group), reverse=True)
            for n2, name in kernels[:top]:
                lines.append(f"{100 * n2 / total:6.1f}%  {us_per_tick * n2 / total:8.2f}      {name}")
            rest = sum(n2 for n2, _ in kernels[top:])
            if rest:
                lines.append(f"{100 * rest / total:6.1f}%  {us_per_tick * rest / total:8.2f}      "
                             f"({len(kernels) - top} more)")
        if group == "other":
            others = sorted(((n2, name) for (g, name), n2 in counts.items() if g == group), reverse=True)
            for n2, name in others[:top]:
                lines.append(f"{100 * n2 / total:6.1f}%  {us_per_tick * n2 / total:8.2f}      {name}")
    lines.append(f"{total} samples")
    return "\n".join(lines)


# -- the command -------------------------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repeats", type=int, default=3, help="timed runs over the log (default 3)")
    p.add_argument("--frequency", type=int, default=10000, help="perf's sampling frequency [Hz] (default 10000)")
    p.add_argument("--top", type=int, default=15, help="kernels listed one by one (default 15)")
    p.add_argument("--keep", metavar="DIR", help="keep perf.data, the marks and the numba cache here")
    p.add_argument("--child", metavar="MARKS", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.repeats < 1 or args.frequency < 1 or args.top < 0:
        print("kernel_profile: --repeats and --frequency must be at least 1, --top at least 0", file=sys.stderr)
        return 2
    if args.child:
        return _child(Path(args.child), args.repeats)
    perf, nm = shutil.which("perf"), shutil.which("nm")
    if perf is None or nm is None:
        missing = " and ".join(n for n, w in (("perf", perf), ("nm", nm)) if w is None)
        print(f"kernel_profile: {missing} not found (install linux-perf / linux-tools and binutils)",
              file=sys.stderr)
        return 2
    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="locbench-profile-"))
    work.mkdir(parents=True, exist_ok=True)
    data, marks_path = work / "perf.data", work / "marks.json"
    env = dict(os.environ, NUMBA_CACHE_DIR=str(work / "numba-cache"))
    shutil.rmtree(env["NUMBA_CACHE_DIR"], ignore_errors=True)  # compiled afresh: cached code has no symbols
    print(f"profiling ekf-online ({args.repeats} runs over the simulated log; the kernels compile first, ~1 min)",
          file=sys.stderr)
    record = subprocess.run([perf, "record", "-k", "CLOCK_MONOTONIC", "-F", str(args.frequency), "-o", str(data),
                             "--", sys.executable, str(Path(__file__).resolve()), "--child", str(marks_path),
                             "--repeats", str(args.repeats)], env=env, capture_output=True, text=True)
    if record.returncode != 0 or not marks_path.exists():
        print(f"kernel_profile: perf record failed (exit {record.returncode}):\n{record.stderr[-2000:]}",
              file=sys.stderr)
        return 1
    marks = json.loads(marks_path.read_text())
    ranges = " ".join(f"{a:.6f},{b:.6f}" for a, b in marks["windows"])
    script = subprocess.run([perf, "script", "-i", str(data), "--time", ranges, "-F", "ip,sym,dso"],
                            capture_output=True, text=True)
    if script.returncode != 0:
        print(f"kernel_profile: perf script failed:\n{script.stderr[-2000:]}", file=sys.stderr)
        return 1
    counts = tally(script.stdout.splitlines())
    us_per_tick = sum(b - a for a, b in marks["windows"]) / marks["ticks"] * 1e6
    print(f"ekf-online: {marks['ticks']} timed ticks, step p50 {marks['step_p50_us']:.2f} us, "
          f"mean {marks['step_mean_us']:.2f} us (under perf); the runs' wall time {us_per_tick:.2f} us per tick "
          f"(the runner's loop and warm-up included); {marks['functions']} compiled functions named")
    print(report(counts, us_per_tick, args.top))
    if not args.keep:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
