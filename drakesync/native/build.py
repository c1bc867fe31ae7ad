"""Compiling the native engine's C source with the system compiler, cached.

The compiler is `$CC` (which may carry options, e.g. `ccache gcc`) or `cc`.
A library is named by the hash of its source, the compiler command, the
flags and the CPU (`host_cpu`: the flags include `-march=native`), under
`$XDG_CACHE_HOME/drakesync/native/` (default `~/.cache/drakesync/native/`):
the same source compiles once per machine,
whichever scenario or network size asks for it.  Libraries are written under
a temporary name and renamed, so concurrent builds never load half a file.

Every cached file (object, library) has its SHA-256 beside it
(`<name>.sha256`), written once the file is complete: a file whose digest
does not match (empty, truncated, overwritten, from a build that was cut
off) is built again, never loaded.  Where the cache cannot be used (the
variable names no folder that can be written, a file or a folder stands
where the cache's own should be), the build goes to a temporary folder
private to the process, removed at its exit, with one warning.
"""

from __future__ import annotations

import atexit
import contextlib
import hashlib
import logging
import os
import platform
import shlex
import shutil
import subprocess
import tempfile
from pathlib import Path

from drakesync.errors import RunRefused
from drakesync.results import atomic_write

logger = logging.getLogger(__name__)

# -O3 -march=native: a third faster than -O2 for the generic x86-64 on this
# machine (docs/native.md).  A library built so runs only on CPUs like the one
# that built it, so the cache key carries the CPU (`host_cpu`): a cache shared
# by machines of several kinds (a home directory on a cluster) keeps one
# library per kind.  The FMU's binary is built for any x86-64 (fmu/native.py).
FLAGS = ("-O3", "-march=native", "-fno-math-errno", "-fPIC")
DIGEST_SUFFIX = ".sha256"
_private: dict[str, Path] = {}  # this process's private cache, once made


def preferred_cache() -> Path:
    """`$XDG_CACHE_HOME/drakesync/native` (default `~/.cache/...`)."""
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "drakesync" / "native"


def cache_dir() -> Path:
    """The folder of cached objects and libraries: `preferred_cache()` where
    it can be written, else this process's private temporary cache
    (`private_cache`, one warning)."""
    place = preferred_cache()
    try:
        place.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=place):
            pass
    except OSError as e:
        return private_cache(_reason(e, place))
    return place


def private_cache(reason: str) -> Path:
    """A temporary cache folder for this process alone, removed at its exit;
    made on the first call, which warns once that the cache cannot be used
    (`reason`)."""
    if "folder" not in _private:
        folder = Path(tempfile.mkdtemp(prefix="drakesync-native-"))
        atexit.register(shutil.rmtree, folder, ignore_errors=True)
        _private["folder"] = folder
        logger.warning("the native build cache cannot be used (%s); building in a temporary folder"
                       " for this run only (set XDG_CACHE_HOME to a folder that can be written)", reason)
    return _private["folder"]


def _reason(error: OSError, place: Path) -> str:
    return f"{error.filename or place}: {error.strerror or error}"


def _digest(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _digest_path(path: Path) -> Path:
    return path.with_name(path.name + DIGEST_SUFFIX)


def is_complete(path: Path) -> bool:
    """Whether `path` is a cached file as its build left it: a regular file
    whose SHA-256 is the one recorded beside it."""
    try:
        return path.is_file() and _digest_path(path).read_text() == _digest(path.read_bytes())
    except OSError:
        return False


def _cached(path: Path) -> Path | None:
    """The complete copy of cache entry `path`: there, or in this process's
    private cache (where an earlier build of this process had to put it)."""
    places = [path] + ([_private["folder"] / path.name] if "folder" in _private else [])
    return next((place for place in places if is_complete(place)), None)


def _publish(built: Path, target: Path) -> Path:
    """Moves the complete file `built` to `target`, its digest recorded
    beside it; where the cache cannot take it (a folder in its place, a
    cache that cannot be written), into the private cache.  The path it
    went to."""
    digest = _digest(built.read_bytes())
    try:
        atomic_write(_digest_path(target), lambda tmp: Path(tmp).write_text(digest))
        os.replace(built, target)
        return target
    except OSError as e:
        fallback = private_cache(_reason(e, target)) / target.name
        shutil.move(built, fallback)
        _digest_path(fallback).write_text(digest)
        return fallback


def _scratch(cache: Path) -> Path:
    """A new temporary folder in `cache` for a build's files (renamed from
    there into the cache), or in the private cache where `cache` cannot
    hold one."""
    try:
        cache.mkdir(parents=True, exist_ok=True)
        return Path(tempfile.mkdtemp(dir=cache, prefix=".build-"))
    except OSError as e:
        return Path(tempfile.mkdtemp(dir=private_cache(_reason(e, cache)), prefix=".build-"))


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


def _named() -> str:
    """The compiler as the user set it: `CC=...`, or `cc`."""
    text = os.environ.get("CC", "").strip()
    return f"CC={text}" if text else "cc"


def compiler() -> list[str] | None:
    """The C compiler command (`$CC` split into words, else `cc`), or None
    where none is found; RunRefused (one line) where `$CC` cannot be split
    into words."""
    try:
        words = shlex.split(os.environ.get("CC", "")) or ["cc"]
    except ValueError as e:
        raise RunRefused(f"{_named()}: not a command ({e}); set CC to a C compiler such as gcc,"
                         " or unset it") from None
    return words if shutil.which(words[0]) else None


def require_compiler() -> list[str]:
    """The compiler command; RunRefused (one line) where there is none."""
    words = compiler()
    if words is None:
        raise RunRefused(f"simulation.engine: native needs a C compiler ($CC or cc) and {_named()}"
                         " was not found; use engine: diagram, or engine: exact where its"
                         " assumptions hold")
    return words


def _key(*parts: str) -> str:
    return hashlib.sha256("\0".join([*parts, *FLAGS, host_cpu()]).encode()).hexdigest()[:32]


def _failed(stderr: str) -> RunRefused:
    first = (stderr.strip().splitlines() or ["no message"])[0][:200]
    return RunRefused(f"simulation.engine: native: the C compiler failed ({_named()}: {first});"
                      " use engine: diagram")


def _check_output(output: Path, what: str) -> None:
    """RunRefused where a compiler that reported success wrote no `output`."""
    if not output.is_file() or output.stat().st_size == 0:
        raise RunRefused(f"simulation.engine: native: the C compiler ({_named()}) wrote no {what};"
                         " set CC to a C compiler such as gcc, or use engine: diagram")


class ObjectFile:
    """One C source compiled to a cached object file, in the background:
    `start` returns at once (the compiler runs beside the caller's work),
    `wait` gives the object's path.  Use as a context manager so that a
    compilation left unwaited is stopped and its files removed."""

    def __init__(self, source: str, *, cache: Path | None = None):
        self._words = require_compiler()
        cache = cache_dir() if cache is None else cache
        self.path = cache / f"drakesync_native_{_key(source, *self._words)}.o"
        self._process = None
        self._tmp = None
        found = _cached(self.path)
        if found is not None:
            self.path = found
            return
        self._tmp = _scratch(cache)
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
                _check_output(self._output, "object file")
                self.path = _publish(self._output, self.path)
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
    found = _cached(library)
    if found is not None:
        return found, True
    started = started or {}
    objects = [started.get(source) or ObjectFile(source, cache=cache) for source in sources]
    with contextlib.ExitStack() as stack:
        for obj in objects:
            stack.enter_context(obj)
        paths = [obj.wait() for obj in objects]
        tmp = _scratch(cache)
        stack.callback(shutil.rmtree, tmp, ignore_errors=True)
        output = tmp / library.name
        done = subprocess.run([*words, *FLAGS, "-shared", "-o", str(output), *map(str, paths), "-lm"],
                              capture_output=True, text=True)
        if done.returncode != 0:
            raise _failed(done.stderr)
        _check_output(output, "library")
        return _publish(output, library), False
