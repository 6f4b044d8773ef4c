"""The numerics: models, designs, plants and compiled kernels (no I/O).

Numba's on-disk cache checks only the file of the function it compiled: a kernel that calls a compiled
function of another module keeps its old machine code after that module changes (numba's documented
limit).  So the cache lives in a directory named after a hash of every source file of this package: any
change here compiles everything afresh once, and nothing stale is ever loaded.
"""
from __future__ import annotations

import hashlib
import os
from pathlib import Path


def _numba_cache_dir() -> str:
    here = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for path in sorted(here.rglob("*.py")):
        digest.update(path.relative_to(here).as_posix().encode())
        digest.update(path.read_bytes())
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "nxt-balance" / "numba"
    return str(base / digest.hexdigest()[:16])


if "NUMBA_CACHE_DIR" not in os.environ:           # set before numba is imported (it reads it once)
    os.environ["NUMBA_CACHE_DIR"] = _numba_cache_dir()
