"""The native build cache (drakesync/native/build.py) against damage: an
unusable cache folder falls back to a private one with one warning; a
damaged cached library or object is built again, never loaded; a compiler
that is no compiler is one line naming CC.

The C translation units here are two tiny functions (a build takes a
fraction of a second)."""

import ctypes
import logging
import os
import shutil
from pathlib import Path

import pytest

from drakesync.errors import RunRefused
from drakesync.native import build

pytestmark = pytest.mark.skipif(shutil.which(os.environ.get("CC", "cc").split()[0]) is None,
                                reason="no C compiler")

ANSWER = "int answer(void);\nint answer(void) { return 42; }\n"
PLUS = "int answer(void);\nint plus(void);\nint plus(void) { return answer() + 1; }\n"
SOURCES = [ANSWER, PLUS]


@pytest.fixture(autouse=True)
def fresh_private_cache(monkeypatch):
    """Every test starts as a new process: no private cache made yet."""
    monkeypatch.setattr(build, "_private", {}, raising=False)


def _plus(library: Path) -> int:
    return ctypes.CDLL(str(library)).plus()


def _warnings(caplog) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]


def _unusable(kind: str, tmp_path: Path) -> str:
    """An XDG_CACHE_HOME whose drakesync/native folder cannot be used."""
    if kind.startswith("/"):
        return kind
    (tmp_path / "drakesync").mkdir()
    (tmp_path / "drakesync" / "native").write_text("x")
    return str(tmp_path)


@pytest.mark.parametrize("kind", ["/dev/null", "/proc/nope", "/sys/kernel", "file for native/"])
def test_unusable_cache_falls_back_with_one_warning(kind, tmp_path, monkeypatch, caplog):
    monkeypatch.setenv("XDG_CACHE_HOME", _unusable(kind, tmp_path))
    with caplog.at_level(logging.WARNING):
        first = build.cache_dir()
        library, hit = build.compile_library(SOURCES)
        assert build.cache_dir() == first           # the same private folder, no second warning
    assert first != build.preferred_cache() and library.parent == first and not hit
    assert _plus(library) == 43
    (warning,) = _warnings(caplog)
    assert "native build cache cannot be used" in warning and "XDG_CACHE_HOME" in warning


def test_usable_cache_is_used_without_a_word(tmp_path, monkeypatch, caplog):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    with caplog.at_level(logging.WARNING):
        assert build.cache_dir() == tmp_path / "drakesync" / "native"
        library, _ = build.compile_library(SOURCES)
        assert build.compile_library(SOURCES) == (library, True)
    assert library.parent == tmp_path / "drakesync" / "native" and not _warnings(caplog)


def test_folder_where_the_library_goes(tmp_path, caplog):
    library, _ = build.compile_library(SOURCES, cache=tmp_path)
    library.unlink()
    library.mkdir()
    with caplog.at_level(logging.WARNING):
        moved, hit = build.compile_library(SOURCES, cache=tmp_path)
        again, hit_again = build.compile_library(SOURCES, cache=tmp_path)   # this process's copy
    assert moved.parent != tmp_path and _plus(moved) == 43 and not hit
    assert (again, hit_again) == (moved, True)
    assert len(_warnings(caplog)) == 1


DAMAGE = {
    "garbage": lambda data: b"\x7fELF garbage" * 100,
    "empty": lambda data: b"",
    "truncated": lambda data: data[: len(data) // 2],      # loading it was SIGBUS
    "one byte flipped": lambda data: data[:-8] + bytes([data[-8] ^ 1]) + data[-7:],
}


@pytest.mark.parametrize("damage", list(DAMAGE))
def test_damaged_library_is_built_again(damage, tmp_path):
    library, _ = build.compile_library(SOURCES, cache=tmp_path)
    library.write_bytes(DAMAGE[damage](library.read_bytes()))
    again, hit = build.compile_library(SOURCES, cache=tmp_path)
    assert (again, hit) == (library, False)
    assert _plus(library) == 43
    assert build.compile_library(SOURCES, cache=tmp_path) == (library, True)


@pytest.mark.parametrize("damage", ["garbage", "truncated"])
def test_damaged_object_is_compiled_again(damage, tmp_path):
    library, _ = build.compile_library(SOURCES, cache=tmp_path)
    library.unlink()                                  # link again from the cached objects
    for obj in tmp_path.glob("*.o"):
        obj.write_bytes(DAMAGE[damage](obj.read_bytes()))
    again, hit = build.compile_library(SOURCES, cache=tmp_path)
    assert (again, hit) == (library, False) and _plus(library) == 43
    assert all(build.is_complete(obj) for obj in tmp_path.glob("*.o"))


@pytest.mark.parametrize("cc, words", [('gcc "', ["CC=gcc \"", "No closing quotation"]),
                                       ("true", ["CC=true", "wrote no object file"])])
def test_compiler_that_is_no_compiler_is_one_line_naming_cc(cc, words, tmp_path, monkeypatch):
    monkeypatch.setenv("CC", cc)
    with pytest.raises(RunRefused) as refused:
        build.compile_library(SOURCES, cache=tmp_path)
    message = str(refused.value)
    assert all(word in message for word in words) and "\n" not in message
    assert not list(tmp_path.glob("drakesync_native_*"))
