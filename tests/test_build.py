"""The on-disk compile cache (build.py): one library per key, nothing half-written, a broken
compiler falls back to CasADi's virtual machine."""

from __future__ import annotations

import shutil

import casadi as ca
import numpy as np
import pytest

from edsvs_opt import build as build_module
from edsvs_opt.build import compiled


def _make() -> list[ca.Function]:
    x = ca.SX.sym("x", 2)
    return [ca.Function("twice", [x], [2 * x])]



@pytest.mark.skipif(shutil.which("gcc") is None, reason="no C compiler")
def test_compile_writes_one_library_and_nothing_else(cache):
    (f,), lib = compiled("unit_test", ["twice"], _make)
    assert lib is not None and lib.parent == cache
    # the library and its manifest: no C file, no build folder left
    assert sorted(p.name for p in cache.iterdir()) == [lib.name, lib.name + ".manifest"]
    assert float(f([1.5, 2.0])[0]) == 3.0


@pytest.mark.skipif(shutil.which("gcc") is None, reason="no C compiler")
def test_cache_hit_builds_nothing(cache):
    _, lib = compiled("unit_test", ["twice"], _make)

    def refuse() -> list[ca.Function]:
        raise AssertionError("a cache hit must not build symbolically")

    (f,), again = compiled("unit_test", ["twice"], refuse)
    assert again == lib
    assert float(f([1.0, 0.0])[0]) == 2.0


def test_broken_compiler_falls_back_to_the_virtual_machine(cache, monkeypatch):
    monkeypatch.setenv("CC", "false")  # a compiler that always fails
    monkeypatch.setattr(build_module.shutil, "which", lambda name: "/bin/false")
    with pytest.warns(UserWarning, match="compiling the model failed"):
        (f,), lib = compiled("unit_test_broken", ["twice"], _make)
    assert lib is None
    assert float(f([1.0, 1.0])[0]) == 2.0
    assert list(cache.iterdir()) == []  # the failed build left nothing


@pytest.mark.skipif(shutil.which("gcc") is None, reason="no C compiler")
@pytest.mark.parametrize("gcc", [True, False])
def test_gcc_params_reach_gcc_only(cache, monkeypatch, gcc):
    """gcc's own flags (a ``--param``, the passes left out) are passed where gcc answered for its
    target, and left out for another compiler, whose other flags are kept."""
    seen: list[list[str]] = []
    monkeypatch.setattr(build_module, "target_flags", lambda cc: ("-march=x",) if gcc else ())
    monkeypatch.setattr(build_module.library_cache, "run_compiler", lambda cmd, cwd: seen.append(cmd) or "stopped")
    with pytest.warns(UserWarning, match="compiling the model failed"):
        compiled("unit_test_param", ["twice"], _make, ("-O1", "--param=ira-max-conflict-table-size=0",
                                                       *build_module.GCC_PASSES_OFF))
    (cmd,) = seen
    assert "-O1" in cmd and ("--param=ira-max-conflict-table-size=0" in cmd) == gcc
    assert all((f in cmd) == gcc for f in build_module.GCC_PASSES_OFF)


@pytest.mark.skipif(shutil.which("gcc") is None, reason="no C compiler")
def test_the_passes_left_out_compute_every_output_to_the_bit(cache):
    """An interval-like straight-line Function (a tire-like saturation chained over sub-steps, its
    Jacobian): compiled with and without :data:`GCC_PASSES_OFF`, every output the same bits."""
    x, p = ca.SX.sym("x", 4), ca.SX.sym("p", 3)
    y = x
    for _ in range(5):
        y = y + 0.01 * ca.vertcat(p[0] * ca.sin(p[1] * ca.atan(p[2] * y[1])), ca.fmax(y[0], y[2]) * y[3],
                                  ca.sqrt(y[0] ** 2 + y[1] ** 2 + 1e-6), ca.tanh(y[2] - y[3]) / (1 + y[0] ** 2))
    f = ca.Function("f", [x, p], [y, ca.jacobian(y, ca.vertcat(x, p))])
    base = ("-O1", "-fPIC", "-shared", "-fvisibility=hidden", "-DGCC_HASCLASSVISIBILITY")
    (a,), _ = compiled("unit_test_passes_on", ["f"], lambda: [f], base)
    (b,), _ = compiled("unit_test_passes_off", ["f"], lambda: [f], (*base, *build_module.GCC_PASSES_OFF))
    rng = np.random.default_rng(0)
    for _ in range(50):
        args = (rng.normal(size=4), rng.uniform(0.5, 2.0, 3))
        for u, v in zip(a(*args), b(*args)):
            assert np.array_equal(np.asarray(u), np.asarray(v))


def test_no_compiler_falls_back_with_a_warning(cache, monkeypatch):
    monkeypatch.setattr(build_module.shutil, "which", lambda name: None)
    with pytest.warns(UserWarning, match="no C compiler found"):
        (f,), lib = compiled("unit_test_none", ["twice"], _make)
    assert lib is None and float(f([0.5, 0.0])[0]) == 1.0


def test_cache_key_covers_every_module_the_generated_code_comes_from():
    # the modules the generated Functions are built from, followed through their package imports
    import ast
    from pathlib import Path

    root = Path(build_module.__file__).resolve().parent
    todo, seen = ["build.py", "reconstruction/interval.py", "reconstruction/hessian.py"], set()
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        here = (root / name).parent
        for node in ast.walk(ast.parse((root / name).read_text())):
            if isinstance(node, ast.ImportFrom) and node.level:
                base = here
                for _ in range(node.level - 1):
                    base = base.parent
                target = base / (node.module.replace(".", "/") + ".py") if node.module else None
                if target is not None and target.exists():
                    todo.append(target.relative_to(root).as_posix())
    assert seen - set(build_module.MODEL_SOURCES) <= {"errors.py", "cache.py"}, sorted(seen)


def test_target_flags_name_the_processor_and_keep_ieee_arithmetic():
    flags = build_module.target_flags("gcc") if shutil.which("gcc") else ()
    if flags:
        assert flags[0].startswith("-march=") and flags[0] != "-march=native" and "-ffp-contract=off" in flags
    a = build_module._library_name("t", "gcc", ("-O2", "-march=skylake", "-ffp-contract=off"))
    b = build_module._library_name("t", "gcc", ("-O2", "-march=znver3", "-ffp-contract=off"))
    assert a != b  # another processor's library is another file


@pytest.mark.skipif(shutil.which("gcc") is None, reason="no C compiler")
def test_compiled_code_rounds_as_the_virtual_machine(cache):
    """x0 x1 + x2 with x0 x1 = 1 - 2^-60 (rounded to 1): a fused multiply-add would give -2^-60, the
    separate operations (CasADi's VM, a generic build) exactly 0."""
    x = ca.SX.sym("x", 3)

    def make() -> list[ca.Function]:
        return [ca.Function("fma_probe", [x], [x[0] * x[1] + x[2]])]

    (f,), lib = compiled("unit_fma_probe", ["fma_probe"], make)
    v = [1.0 + 2.0**-30, 1.0 - 2.0**-30, -1.0]
    assert lib is not None
    assert float(f(v)) == float(make()[0](v)) == 0.0


def test_built_once_runs_a_function_once_for_threads_asking_at_the_same_time():
    """Two threads ask for the same arguments while the first call is still running: the function runs
    once and both get its result; other arguments run on their own; defaults and keywords are one key."""
    import threading
    import time as _time

    from edsvs_opt.build import built_once

    runs: list[tuple] = []

    @built_once
    def slow(a, b=2):
        runs.append((a, b))
        _time.sleep(0.2)
        return object()

    out: list[object] = []
    threads = [threading.Thread(target=lambda: out.append(slow(1))) for _ in range(2)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert runs == [(1, 2)] and out[0] is out[1]
    assert slow(1, b=2) is out[0] and slow(a=1) is out[0]
    assert slow.done(1) and slow.done(1, 2) and not slow.done(3)
    slow(3)
    assert runs == [(1, 2), (3, 2)] and slow.done(a=3)
    slow.cache_clear()
    assert not slow.done(1)
