"""The compiled libraries on disk: verified before they are loaded, published whole, built under a
timeout.

Each library ``edsvs_<tag>_<key>.so`` has a manifest ``<library>.manifest`` (its size and SHA-256),
written after a successful build. A library is loaded only if it matches its manifest: a truncated,
empty, garbage or foreign file under the right name (which ``dlopen`` could crash on with SIGBUS)
is rebuilt, with a one-line warning. Build folders (``.build-*``) left by a killed process are
removed once older than an hour.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import stat
import subprocess
import time
import warnings
from pathlib import Path

from .cache import private_build_dir, trusted_cache_dir

COMPILE_TIMEOUT_S = 900.0
"""Longest a compiler run may take (``$EDSVS_OPT_COMPILE_TIMEOUT`` in seconds overrides); the largest
model compiles in about 30 s."""

ORPHAN_AGE_S = 3600.0
"""Age after which a build folder is an orphan (its process was killed) and is removed."""

BUILD_PREFIX = ".build-"


def compile_timeout() -> float:
    """:data:`COMPILE_TIMEOUT_S`, or ``$EDSVS_OPT_COMPILE_TIMEOUT`` when it is a positive number."""
    try:
        value = float(os.environ.get("EDSVS_OPT_COMPILE_TIMEOUT", COMPILE_TIMEOUT_S))
    except ValueError:
        return COMPILE_TIMEOUT_S
    return value if value > 0 else COMPILE_TIMEOUT_S


def manifest_path(lib: Path) -> Path:
    """The manifest beside the library ``lib``."""
    return lib.with_name(lib.name + ".manifest")


def _digest(path: Path) -> tuple[int, str]:
    """Size and SHA-256 of a file."""
    h, size = hashlib.sha256(), 0
    with open(path, "rb") as fh:
        while block := fh.read(1 << 20):
            h.update(block)
            size += len(block)
    return size, h.hexdigest()


def verified(lib: Path) -> bool:
    """Whether ``lib`` exists and matches its manifest; a damaged one is reported (one warning) and
    left to be rebuilt."""
    try:
        st = os.lstat(lib)
    except FileNotFoundError:
        return False
    except OSError as exc:
        return _damaged(lib, f"cannot be read ({exc.strerror or exc})")
    if not stat.S_ISREG(st.st_mode):
        return _damaged(lib, "is not a regular file")
    try:
        want = json.loads(manifest_path(lib).read_text())
        size, sha = int(want["size"]), str(want["sha256"])
    except (OSError, ValueError, KeyError, TypeError):
        return _damaged(lib, "has no valid manifest")
    if st.st_size != size:
        return _damaged(lib, f"is {st.st_size} bytes, its manifest says {size} (truncated or replaced)")
    try:
        got = _digest(lib)[1]
    except OSError as exc:
        return _damaged(lib, f"cannot be read ({exc.strerror or exc})")
    if got != sha:
        return _damaged(lib, "does not match its manifest's SHA-256 (damaged or foreign)")
    return True


def _damaged(lib: Path, why: str) -> bool:
    warnings.warn(f"the cached library {lib.name} {why}: rebuilding it", stacklevel=4)
    return False


def find(name: str) -> Path | None:
    """The verified library ``name`` in the trusted cache or in this process's private build folder."""
    folders = [trusted_cache_dir()]
    if private_build_dir.cache_info().currsize:  # a private folder exists only once used
        folders.append(private_build_dir())
    for folder in folders:
        if folder is not None and verified(folder / name):
            return folder / name
    return None


def publish(built: Path, lib: Path) -> None:
    """Move the freshly built library ``built`` to ``lib``: its manifest first, then the library, each
    renamed atomically (another process sees a whole file or none)."""
    size, sha = _digest(built)
    tmp = built.with_name(built.name + ".manifest")
    tmp.write_text(json.dumps({"size": size, "sha256": sha}) + "\n")
    os.replace(tmp, manifest_path(lib))
    os.replace(built, lib)


def clean_orphans(folder: Path, now: float | None = None) -> None:
    """Remove the build folders in ``folder`` older than :data:`ORPHAN_AGE_S`."""
    now = time.time() if now is None else now
    try:
        entries = list(folder.iterdir())
    except OSError:
        return
    for entry in entries:
        try:
            if entry.name.startswith(BUILD_PREFIX) and now - entry.lstat().st_mtime > ORPHAN_AGE_S:
                shutil.rmtree(entry, ignore_errors=True)
        except OSError:
            continue


_RUNNING: set[subprocess.Popen] = set()
"""Compiler processes running now (killed by :func:`kill_running` when the build is interrupted)."""


def _kill(proc: subprocess.Popen) -> None:
    """Kill the process group of ``proc`` (the compiler and the programs it started)."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except OSError:
        proc.kill()


def kill_running() -> None:
    """Kill every compiler still running (an interrupted build leaves no compiler behind)."""
    for proc in list(_RUNNING):
        _kill(proc)


def run_compiler(cmd: list[str], cwd: Path, timeout: float | None = None) -> str | None:
    """Run the compiler command ``cmd`` in ``cwd``: None on success, else one line saying why not.

    The compiler and its children run in their own process group, killed whole at the timeout or
    when the caller is interrupted.
    """
    timeout = compile_timeout() if timeout is None else timeout
    try:
        proc = subprocess.Popen(cmd, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                start_new_session=True)
    except OSError as exc:
        return f"cannot run {cmd[0]}: {exc.strerror or exc}"
    _RUNNING.add(proc)
    try:
        _, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        _kill(proc)
        proc.communicate()
        return f"{cmd[0]} did not finish within {timeout:g} s (killed)"
    except BaseException:
        _kill(proc)
        raise
    finally:
        _RUNNING.discard(proc)
    if proc.returncode:
        text = " ".join(err.split())
        return text[:200] or f"{cmd[0]} exited with status {proc.returncode}"
    return None
