"""Where edsvs_opt keeps what it builds once per machine: compiled models and pint's parsed units.

What the cache holds is code: the libraries are loaded with ``dlopen`` and pint's cache with
``pickle``. A cache directory that another user owns, or that group or others may write, is not
used (one warning); a directory that cannot be written is read, and new builds go to a private
temporary folder that lives as long as the process.
"""

from __future__ import annotations

import atexit
import os
import shutil
import stat
import tempfile
import warnings
from functools import cache, lru_cache
from pathlib import Path


def cache_dir() -> Path:
    """``$EDSVS_OPT_CACHE`` or ``~/.cache/edsvs_opt`` (as configured; see :func:`trusted_cache_dir`)."""
    env = os.environ.get("EDSVS_OPT_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "edsvs_opt"


def untrusted_reason(path: Path) -> str | None:
    """Why the existing directory ``path`` cannot be trusted with code, or None: it must be a
    directory owned by this user that neither group nor others may write."""
    try:
        st = os.stat(path)
    except OSError as exc:
        return f"cannot be read ({exc.strerror or exc})"
    if not stat.S_ISDIR(st.st_mode):
        return "is not a directory"
    if hasattr(os, "getuid") and st.st_uid != os.getuid():
        return f"is owned by another user (uid {st.st_uid})"
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        return f"is writable by group or others (mode {stat.S_IMODE(st.st_mode):o})"
    return None


def _warn(message: str) -> None:
    warnings.warn(message, stacklevel=3)


@cache
def _trusted(path: Path) -> Path | None:
    """``path`` created (mode 0700) if missing, or None with a warning if it cannot be trusted."""
    if path.exists() and not path.is_dir():
        _warn(f"the cache directory {str(path)!r} is not a directory; not using it")
        return None
    try:
        path.mkdir(mode=0o700, parents=True, exist_ok=True)
    except OSError as exc:
        _warn(f"the cache directory {str(path)!r} cannot be created ({exc.strerror or exc}); not using it")
        return None
    why = untrusted_reason(path)
    if why is not None:
        _warn(f"the cache directory {str(path)!r} {why}: not using it (the cache holds code that is loaded); "
              f"set EDSVS_OPT_CACHE to a directory of your own")
        return None
    return path


def trusted_cache_dir() -> Path | None:
    """:func:`cache_dir` if it can be trusted with code (created if missing), else None (warned once)."""
    return _trusted(cache_dir())


def writable(path: Path) -> bool:
    """Whether new files can be created in the directory ``path``."""
    return os.access(path, os.W_OK | os.X_OK)


@lru_cache(maxsize=1)
def private_build_dir() -> Path:
    """A private temporary folder for this process's builds (removed at exit)."""
    path = Path(tempfile.mkdtemp(prefix="edsvs_opt-"))
    atexit.register(shutil.rmtree, path, ignore_errors=True)
    return path


def build_dir() -> Path:
    """Where new libraries go: the trusted cache if writable, else a private temporary folder (with a
    warning, once)."""
    trusted = trusted_cache_dir()
    if trusted is not None and writable(trusted):
        return trusted
    if trusted is not None:
        _warn_once_unwritable(trusted)
    return private_build_dir()


@cache
def _warn_once_unwritable(path: Path) -> None:
    _warn(f"the cache directory {str(path)!r} cannot be written: building in a private temporary folder "
          f"(the build is not kept for the next run)")
