"""The ALIV3 vehicle science: model, actuators, sensors, linearisation, LQR, estimators.

No I/O here. The hot paths are numba kernels compiled with ``cache=True``; numba keys its
cache on each function's own source file only, so a kernel that calls into an edited module
would keep stale machine code. We therefore point numba's cache at a folder named by a hash
of this package's sources: any edit gives a fresh cache.
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path


def _use_source_keyed_numba_cache() -> None:
    if "NUMBA_CACHE_DIR" in os.environ:
        return
    digest = hashlib.sha1()
    for path in sorted(Path(__file__).parent.rglob("*.py")):
        digest.update(path.read_bytes())
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    cache_dir = str(base / "aliv" / "numba" / digest.hexdigest()[:16])
    os.environ["NUMBA_CACHE_DIR"] = cache_dir
    if "numba" in sys.modules:  # numba read its configuration already
        sys.modules["numba"].config.CACHE_DIR = cache_dir


_use_source_keyed_numba_cache()
