"""Compiling the native engine's C source with the system compiler, cached.

The compiler is `$CC` (which may carry options, e.g. `ccache gcc`) or `cc`.
A library is named by the hash of its source, the compiler command and the
flags, under `$XDG_CACHE_HOME/drakesync/native/` (default
`~/.cache/drakesync/native/`): the same source compiles once per machine,
whichever scenario or network size asks for it.  Libraries are written under
a temporary name and renamed, so concurrent builds never load half a file.
"""

from __future__ import annotations

import hashlib
import os
import shlex
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

from drakesync.errors import RunRefused

# -O2 only: -march=native made no measurable difference (docs/native.md) and
# would tie cached libraries to one machine.
FLAGS = ("-O2", "-fno-math-errno", "-shared", "-fPIC")


def cache_dir() -> Path:
    """The folder of cached generated code and libraries."""
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "drakesync" / "native"


def compiler() -> list[str] | None:
    """The C compiler command (`$CC` split into words, else `cc`), or None
    where none is found."""
    words = shlex.split(os.environ.get("CC", "")) or ["cc"]
    return words if shutil.which(words[0]) else None


def require_compiler() -> list[str]:
    """The compiler command; RunRefused (one line) where there is none."""
    words = compiler()
    if words is None:
        raise RunRefused("simulation.engine: native needs a C compiler ($CC or cc) and none"
                         " was found; use engine: diagram, or engine: exact where its"
                         " assumptions hold")
    return words


def compile_library(source: str, *, cache: Path | None = None) -> tuple[Path, float, bool]:
    """(library path, compile seconds, cache hit) of C `source`."""
    words = require_compiler()
    cache = cache_dir() if cache is None else cache
    key = hashlib.sha256("\0".join([source, *words, *FLAGS]).encode()).hexdigest()[:32]
    library = cache / f"drakesync_native_{key}.so"
    if library.is_file():
        return library, 0.0, True
    cache.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(dir=cache, prefix=".build-") as tmp:
        c_file = Path(tmp) / "network.c"
        c_file.write_text(source)
        output = Path(tmp) / library.name
        done = subprocess.run([*words, *FLAGS, "-o", str(output), str(c_file), "-lm"],
                              capture_output=True, text=True)
        if done.returncode != 0:
            first = (done.stderr.strip().splitlines() or ["no message"])[0][:200]
            raise RunRefused(f"simulation.engine: native: the C compiler failed ({first});"
                             " use engine: diagram")
        os.replace(output, library)
    return library, time.perf_counter() - start, False
