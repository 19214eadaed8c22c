"""tools/kernel_profile.py: numba's symbols get readable names, the perf map holds a compiled function at its
address, perf's samples are tallied by where they fell, and a missing perf is a clear error."""

from __future__ import annotations

import importlib.util
import shutil
import sys
import types

import numba
import pytest

from tests.data_paths import REPO


@pytest.fixture(scope="module")
def tool():
    spec = importlib.util.spec_from_file_location("locbench_kernel_profile_tool", REPO / "tools" / "kernel_profile.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def _tiny_kernel(a):
    return 2.0 * a + 1.0


@pytest.fixture(scope="module")
def compiled():
    """A dispatcher compiled in this process (not loaded from numba's cache, which keeps no symbols)."""
    dispatcher = numba.njit(cache=False)(_tiny_kernel)
    assert dispatcher(1.0) == 3.0
    (cres,) = dispatcher.overloads.values()
    return dispatcher, cres


def test_a_numba_symbol_is_named_by_its_module_and_function(tool, compiled):
    _, cres = compiled
    mangled = cres.fndesc.llvm_func_name
    assert mangled.startswith("_ZN")
    assert tool.short_name(mangled) == f"{__name__}._tiny_kernel"
    assert tool.short_name("cfunc." + mangled) == f"cfunc {__name__}._tiny_kernel"
    # a closure's "<locals>" scope (escaped as _3clocals_3e) is left out, the wrapper says what it is
    closure = "_ZN7cpython6fusion12_ekf_kernels15_layout_kernels12_3clocals_3e11update_n_n8B3v98B40c8tJTIeE5Arr"
    assert tool.short_name(closure) == "cpython wrapper of fusion._ekf_kernels.update_n_n8"
    assert tool.short_name("NRT_incref") == "NRT_incref"


@pytest.mark.skipif(shutil.which("nm") is None, reason="nm (binutils) is not installed")
def test_the_perf_map_holds_a_compiled_function_at_its_entry_address(tool, compiled):
    dispatcher, cres = compiled
    module = types.ModuleType("holder")
    module.kernel = dispatcher
    module.kernels = {8: (dispatcher,)}  # found inside module-level containers too, listed once
    lines = tool.perf_map_lines([module])
    entries = [line.split(" ", 2) for line in lines]
    named = [(start, size) for start, size, name in entries if name == f"{__name__}._tiny_kernel"]
    assert len(named) == 1
    # its numba wrappers are named as what they are
    assert {name for _, _, name in entries} >= {f"cpython wrapper of {__name__}._tiny_kernel",
                                                f"cfunc {__name__}._tiny_kernel"}
    start, size = named[0]
    assert int(start, 16) == cres.library.get_pointer_to_function(cres.fndesc.llvm_func_name)
    assert 0 < int(size, 16) < 1 << 16
    assert [int(line.split()[0], 16) for line in lines] == sorted(int(line.split()[0], 16) for line in lines)


def test_samples_are_tallied_by_where_they_fell(tool):
    script = [
        "    7f8149262abc fusion._ekf_kernels.update_n_n8+0x12 (/tmp/perf-4242.map)",
        "    7f8149262abd fusion._ekf_kernels.update_n_n8+0x30 (/tmp/perf-4242.map)",
        "    7f81492a0000 cpython wrapper of fusion._ekf_kernels.online_n_n8+0x4 (/tmp/perf-4242.map)",
        "    7f81492b0000 [unknown] ([JIT] tid 4242)",
        "    7f2000001000 _PyEval_EvalFrameDefault+0x5d (/usr/lib/libpython3.11.so.1.0)",
        "    7f2000002000 PyArray_AssignArray+0x10 (/venv/numpy/core/_multiarray_umath.cpython-311-x86_64-linux-gnu.so)",
        "    7f2000003000 __memmove_avx512_unaligned_erms+0x1 (/usr/lib/x86_64-linux-gnu/libc.so.6)",
        "    ffffffff81000000 clear_page_erms+0x7 ([kernel.kallsyms])",
        "    7f2000004000 llvm::Value::setName(llvm::Twine const&)+0x2 (/venv/llvmlite/binding/libllvmlite.so)",
        "    7f2000005000 [unknown] ([unknown])",
        "not a sample line",
    ]
    counts = tool.tally(script)
    assert counts[("compiled kernels", "fusion._ekf_kernels.update_n_n8")] == 2
    assert counts[("compiled kernels", "cpython wrapper of fusion._ekf_kernels.online_n_n8")] == 1
    assert counts[("compiled kernels", "(unnamed JIT code)")] == 1
    assert counts[("Python interpreter", "")] == 1
    assert counts[("numpy", "")] == 1
    assert counts[("libc / libm (malloc, memcpy, math)", "")] == 1
    assert counts[("operating system", "")] == 1
    assert counts[("other", "libllvmlite.so")] == 1
    assert counts[("other", "[unknown]")] == 1  # code perf could not place is not called the OS's
    assert sum(counts.values()) == 10
    table = tool.report(counts, us_per_tick=10.0, top=1)
    # 4 of 10 samples in the kernels: 40 % of a 10 us tick is 4 us; update_n alone 2 of 10
    assert " 40.0%      4.00  compiled kernels" in table
    assert " 20.0%      2.00      fusion._ekf_kernels.update_n_n8" in table
    assert "(2 more)" in table
    assert table.endswith("10 samples")
    assert tool.report(tool.tally([]), 9.0, 1) == "no samples in the timed window"


def test_without_perf_the_tool_says_what_to_install(tool, monkeypatch, capsys):
    monkeypatch.setattr(tool.shutil, "which", lambda name: None if name == "perf" else "/usr/bin/" + name)
    assert tool.main([]) == 2
    err = capsys.readouterr().err
    assert "perf not found" in err and "linux-perf" in err


def test_impossible_options_are_refused(tool, capsys):
    assert tool.main(["--repeats", "0"]) == 2
    assert "--repeats" in capsys.readouterr().err
