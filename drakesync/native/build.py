"""Compiling the native engine's C source with the system compiler, cached.

The compiler is `$CC` (which may carry options, e.g. `ccache gcc`) or `cc`.
A library is named by the hash of its source, the compiler command, the
flags and the CPU (`host_cpu`: the flags include `-march=native`), under
`$XDG_CACHE_HOME/drakesync/native/` (default `~/.cache/drakesync/native/`):
the same source compiles once per machine,
whichever scenario or network size asks for it.  Libraries are written under
a temporary name and renamed, so concurrent builds never load half a file.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import platform
import shlex
import shutil
import subprocess
import tempfile
from pathlib import Path

from drakesync.errors import RunRefused

# -O3 -march=native: a third faster than -O2 for the generic x86-64 on this
# machine (docs/native.md).  A library built so runs only on CPUs like the one
# that built it, so the cache key carries the CPU (`host_cpu`): a cache shared
# by machines of several kinds (a home directory on a cluster) keeps one
# library per kind.  The FMU's binary is built for any x86-64 (fmu/native.py).
FLAGS = ("-O3", "-march=native", "-fno-math-errno", "-fPIC")


def cache_dir() -> Path:
    """The folder of cached generated code and libraries."""
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "drakesync" / "native"


def host_cpu() -> str:
    """What `-march=native` compiles for: the CPU's model and feature flags
    (Linux `/proc/cpuinfo`), else the platform's processor name."""
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        lines = []
    found = {}
    for line in lines:
        key, _, value = line.partition(":")
        found.setdefault(key.strip(), value.strip())
    return "\n".join(filter(None, [found.get("model name"), found.get("flags"),
                                   platform.machine(), platform.processor()]))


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


def _key(*parts: str) -> str:
    return hashlib.sha256("\0".join([*parts, *FLAGS, host_cpu()]).encode()).hexdigest()[:32]


def _failed(stderr: str) -> RunRefused:
    first = (stderr.strip().splitlines() or ["no message"])[0][:200]
    return RunRefused(f"simulation.engine: native: the C compiler failed ({first}); use engine: diagram")


class ObjectFile:
    """One C source compiled to a cached object file, in the background:
    `start` returns at once (the compiler runs beside the caller's work),
    `wait` gives the object's path.  Use as a context manager so that a
    compilation left unwaited is stopped and its files removed."""

    def __init__(self, source: str, *, cache: Path | None = None):
        self._words = require_compiler()
        self._cache = cache_dir() if cache is None else cache
        self.path = self._cache / f"drakesync_native_{_key(source, *self._words)}.o"
        self._process = None
        self._tmp = None
        if self.path.is_file():
            return
        self._cache.mkdir(parents=True, exist_ok=True)
        self._tmp = Path(tempfile.mkdtemp(dir=self._cache, prefix=".build-"))
        c_file = self._tmp / "part.c"
        c_file.write_text(source)
        self._output = self._tmp / self.path.name
        self._process = subprocess.Popen(
            [*self._words, *FLAGS, "-c", "-o", str(self._output), str(c_file)],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)

    def wait(self) -> Path:
        """The object file (RunRefused where the compiler failed)."""
        if self._process is not None:
            _, stderr = self._process.communicate()
            try:
                if self._process.returncode != 0:
                    raise _failed(stderr)
                os.replace(self._output, self.path)
            finally:
                self._process = None
                self._cleanup()
        return self.path

    def _cleanup(self) -> None:
        if self._tmp is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)
            self._tmp = None

    def __enter__(self) -> ObjectFile:
        return self

    def __exit__(self, *exc) -> None:
        if self._process is not None:
            self._process.kill()
            self._process.wait()
            self._process = None
        self._cleanup()


def compile_library(sources: list[str], *, cache: Path | None = None,
                    started: dict[str, ObjectFile] | None = None) -> tuple[Path, bool]:
    """(library path, cache hit) of the C translation units `sources`, each
    compiled to its own cached object (`started`: those already compiling,
    by source) and linked.  An object is shared by every library that
    holds its source: the native core's, by all the scenarios of one joint
    count."""
    words = require_compiler()
    cache = cache_dir() if cache is None else cache
    library = cache / f"drakesync_native_{_key(*sources, *words)}.so"
    if library.is_file():
        return library, True
    started = started or {}
    objects = [started.get(source) or ObjectFile(source, cache=cache) for source in sources]
    with contextlib.ExitStack() as stack:
        for obj in objects:
            stack.enter_context(obj)
        paths = [obj.wait() for obj in objects]
        tmp = Path(stack.enter_context(tempfile.TemporaryDirectory(dir=cache, prefix=".build-")))
        output = tmp / library.name
        done = subprocess.run([*words, *FLAGS, "-shared", "-o", str(output), *map(str, paths), "-lm"],
                              capture_output=True, text=True)
        if done.returncode != 0:
            raise _failed(done.stderr)
        os.replace(output, library)
    return library, False
