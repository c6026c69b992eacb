"""Faults of the compile cache (build.py, library_cache.py, cache.py): a damaged or foreign library
is rebuilt with a warning, never loaded; an unwritable or untrusted cache is not used; a hanging
compiler is killed; a full disk falls back to CasADi's virtual machine; orphans are removed."""

from __future__ import annotations

import errno
import os
import shutil
import time
from pathlib import Path

import casadi as ca
import pytest

from edsvs_opt import build as build_module
from edsvs_opt import cache as cache_module
from edsvs_opt import library_cache
from edsvs_opt.build import compiled

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="no C compiler")


def _make() -> list[ca.Function]:
    x = ca.SX.sym("x", 2)
    return [ca.Function("twice", [x], [2 * x])]


def _make_other() -> list[ca.Function]:
    x = ca.SX.sym("x", 2)
    return [ca.Function("twice", [x], [3 * x])]



def _works(f: ca.Function) -> bool:
    return float(f([1.5, 2.0])[0]) == 3.0


def _replace(lib, data: bytes) -> None:
    """New content under the library's name, as a new file: this process has the old one mapped
    (truncating that in place would crash it with SIGBUS, as a run between two runs never does)."""
    tmp = lib.with_name("damaged")
    tmp.write_bytes(data)
    os.replace(tmp, lib)


def _damage(lib, how: str) -> None:
    data = lib.read_bytes()
    _replace(lib, {"truncated": data[: len(data) // 2], "empty": b"",
                   "garbage": os.urandom(len(data))}[how])  # garbage: the right size, not the right bytes


@pytest.mark.parametrize("how, why", [("truncated", "truncated or replaced"), ("empty", "truncated or replaced"),
                                      ("garbage", "damaged or foreign")])
def test_a_damaged_library_is_rebuilt_with_a_warning(cache, how, why):
    _, lib = compiled("fault_test", ["twice"], _make)
    _damage(lib, how)
    with pytest.warns(UserWarning, match=f"the cached library {lib.name} .*{why}.*: rebuilding it"):
        (f,), again = compiled("fault_test", ["twice"], _make)
    assert again == lib and _works(f)
    assert library_cache.verified(lib)  # healed: the next run loads it without a word


def test_a_foreign_library_under_the_right_name_is_rebuilt(cache):
    _, lib = compiled("fault_test", ["twice"], _make)
    _, other = compiled("fault_other", ["twice"], _make_other)
    _replace(lib, other.read_bytes())  # a valid library, of another model
    with pytest.warns(UserWarning, match="damaged or foreign"):
        (f,), _ = compiled("fault_test", ["twice"], _make)
    assert _works(f)


def test_a_library_without_manifest_is_rebuilt(cache):
    _, lib = compiled("fault_test", ["twice"], _make)
    library_cache.manifest_path(lib).unlink()
    with pytest.warns(UserWarning, match="has no valid manifest"):
        (f,), _ = compiled("fault_test", ["twice"], _make)
    assert _works(f) and library_cache.manifest_path(lib).is_file()


def test_a_read_only_cache_builds_in_a_private_folder(cache, monkeypatch):
    cache.mkdir(mode=0o700)
    monkeypatch.setattr(cache_module, "writable", lambda path: False)  # root ignores a mode of 0500
    cache_module._warn_once_unwritable.cache_clear()
    with pytest.warns(UserWarning, match="cannot be written: building in a private temporary folder"):
        (f,), lib = compiled("fault_ro", ["twice"], _make)
    assert _works(f) and lib.parent == cache_module.private_build_dir()
    assert list(cache.iterdir()) == []


@pytest.mark.parametrize("mode", [0o777, 0o770])
def test_a_cache_others_can_write_is_not_used(tmp_path, monkeypatch, mode):
    shared = tmp_path / f"shared{mode:o}"
    shared.mkdir()
    os.chmod(shared, mode)
    monkeypatch.setenv("EDSVS_OPT_CACHE", str(shared))
    with pytest.warns(UserWarning, match=f"is writable by group or others \\(mode {mode:o}\\): not using it"):
        (f,), lib = compiled("fault_shared", ["twice"], _make)
    assert _works(f) and lib.parent != shared and list(shared.iterdir()) == []


def test_a_hanging_compiler_is_killed_and_the_vm_used(cache, tmp_path, monkeypatch):
    hang = tmp_path / "hanging-cc"
    hang.write_text("#!/bin/sh\nsleep 60\n")
    hang.chmod(0o755)
    monkeypatch.setenv("CC", str(hang))
    monkeypatch.setenv("EDSVS_OPT_COMPILE_TIMEOUT", "1")
    start = time.monotonic()
    with pytest.warns(UserWarning, match="did not finish within 1 s"):
        (f,), lib = compiled("fault_hang", ["twice"], _make)
    assert time.monotonic() - start < 10
    assert lib is None and _works(f)
    assert list(cache.iterdir()) == []  # no build folder left


class _FullDiskGenerator(ca.CodeGenerator):
    def generate(self, *args, **kwargs):  # CasADi's own writer fails with a RuntimeError
        raise RuntimeError(".../casadi/core/code_generator.cpp:42: Error in CodeGenerator::generate:\n"
                           "No space left on device")


@pytest.mark.parametrize("where", ["casadi", "source", "library"])
def test_a_full_disk_falls_back_to_the_vm(cache, monkeypatch, where):
    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    if where == "casadi":
        monkeypatch.setattr(build_module.ca, "CodeGenerator", _FullDiskGenerator)
    elif where == "source":
        monkeypatch.setattr(build_module, "_inline_min_max", full)
    else:
        monkeypatch.setattr(library_cache, "publish", full)
    with pytest.warns(UserWarning, match="compiling the model failed \\(cannot write the .*No space left on device"):
        (f,), lib = compiled(f"fault_full_{where}", ["twice"], _make)
    assert lib is None and _works(f)
    assert list(cache.iterdir()) == []


def test_orphaned_build_folders_older_than_an_hour_are_removed(cache):
    cache.mkdir(mode=0o700)
    old, new = cache / ".build-old", cache / ".build-new"
    old.mkdir(), new.mkdir()
    (old / "edsvs_model.c").write_text("/* left by a killed compile */")
    hours_ago = time.time() - 2 * library_cache.ORPHAN_AGE_S
    os.utime(old, (hours_ago, hours_ago))
    compiled("fault_orphan", ["twice"], _make)
    assert not old.exists() and new.exists()  # a build under way in another process is left alone


def test_the_compile_timeout_setting():
    assert library_cache.compile_timeout() == library_cache.COMPILE_TIMEOUT_S
    os.environ["EDSVS_OPT_COMPILE_TIMEOUT"] = "oops"
    try:
        assert library_cache.compile_timeout() == library_cache.COMPILE_TIMEOUT_S
    finally:
        del os.environ["EDSVS_OPT_COMPILE_TIMEOUT"]


COMPILE_ONE = """
import sys
import casadi as ca
from edsvs_opt.build import compiled
x = ca.SX.sym("x", 2)
(f,), lib = compiled("fault_concurrent", ["twice"], lambda: [ca.Function("twice", [x], [2 * x])])
assert lib is not None and float(f([1.5, 2.0])[0]) == 3.0
print(lib)
"""


def test_concurrent_compiles_into_one_cache_make_one_verified_library(cache):
    import subprocess
    import sys

    env = dict(os.environ, EDSVS_OPT_CACHE=str(cache))
    procs = [subprocess.Popen([sys.executable, "-W", "error", "-c", COMPILE_ONE], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(4)]
    results = [p.communicate(timeout=120) + (p.returncode,) for p in procs]
    assert all(code == 0 for _, _, code in results), results  # -W error: not even a warning
    libs = {out.strip() for out, _, _ in results}
    assert len(libs) == 1
    lib = Path(libs.pop())
    assert sorted(p.name for p in cache.iterdir() if p.name != "pint") == [lib.name, lib.name + ".manifest"]
    assert library_cache.verified(lib)


def test_pints_unit_cache_is_not_used_in_an_untrusted_directory(tmp_path):
    import subprocess
    import sys

    shared = tmp_path / "shared"
    shared.mkdir()
    os.chmod(shared, 0o777)
    code = "from edsvs_opt.units import to_si; print(to_si('3 ft', 'length', 'x'))"
    r = subprocess.run([sys.executable, "-c", code], env=dict(os.environ, EDSVS_OPT_CACHE=str(shared)),
                       capture_output=True, text=True, timeout=60, check=False)
    assert r.returncode == 0 and float(r.stdout) == pytest.approx(0.9144)
    assert "is writable by group or others (mode 777): not using it" in r.stderr
    assert list(shared.iterdir()) == []  # no pickle written (or read) there


def test_an_interrupted_build_kills_its_compiler(cache, tmp_path, monkeypatch):
    import threading

    hang = tmp_path / "hanging-cc"
    pid_file = tmp_path / "pid"
    # answers the processor query (build.target_flags) at once; the compile itself hangs
    finished = tmp_path / "finished"
    hang.write_text(f'#!/bin/sh\ncase "$*" in *--help=target*) exit 0;; esac\necho $$ > {pid_file}\n'
                    f'sleep 60\ntouch {finished}\n')
    hang.chmod(0o755)
    monkeypatch.setenv("CC", str(hang))

    def interrupt() -> None:
        while not pid_file.exists() or not pid_file.read_text().strip():
            time.sleep(0.05)
        library_cache.kill_running()  # what an interrupt of the build does

    threading.Thread(target=interrupt, daemon=True).start()
    with pytest.warns(UserWarning, match="compiling the model failed"):
        (f,), lib = compiled("fault_interrupt", ["twice"], _make)
    assert not finished.exists()  # killed, not waited for
    assert lib is None and _works(f)
    pid = int(pid_file.read_text())
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)
    assert list(cache.iterdir()) == []
