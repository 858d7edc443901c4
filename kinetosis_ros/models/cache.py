"""The one cache directory of kinetosis_ros: filter designs and ahead-of-time compiled kernels.

``$KINETOSIS_CACHE_DIR``, else ``$XDG_CACHE_HOME/kinetosis_ros``, else
``~/.cache/kinetosis_ros``.  Everything in it is derived and safe to delete.
"""
from __future__ import annotations

import os
from pathlib import Path


def cache_dir() -> Path | None:
    """The cache directory (see the module doc); None when there is no home directory to put
    it in (then nothing is cached: every run designs its filters and JIT-compiles)."""
    explicit = os.environ.get("KINETOSIS_CACHE_DIR")
    if explicit:
        return Path(explicit)
    try:
        base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    except (RuntimeError, KeyError):   # no HOME and no passwd entry
        return None
    return Path(base) / "kinetosis_ros"
