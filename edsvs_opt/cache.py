"""Where edsvs_opt keeps what it builds once per machine: compiled models and pint's parsed units."""

from __future__ import annotations

import os
from pathlib import Path


def cache_dir() -> Path:
    """``$EDSVS_OPT_CACHE`` or ``~/.cache/edsvs_opt``."""
    env = os.environ.get("EDSVS_OPT_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "edsvs_opt"
