"""The compiled-function cache (toptray.compiled): built for this CPU where it can be
identified, never loaded on another CPU, portable where the compiler refuses -march=native.

The compiler is the system's ``cc`` behind a logging wrapper script, so that the tests see the
flags of every call; the function compiled is a tiny one (x * x), which compiles in well under a
second."""

from __future__ import annotations

import shutil
import stat

import casadi as ca
import pytest

from toptray import compiled as comp

pytestmark = pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler on this machine")


def _wrapper(tmp_path, refuse_native: bool):
    """A compiler that logs its arguments (one call per line) and calls cc; with
    ``refuse_native`` it fails, as a compiler without the flag would, when given -march=native."""
    log = tmp_path / "cc.log"
    script = tmp_path / "fake-cc"
    refuse = 'case " $* " in *" -march=native "*) echo "unsupported -march=native" >&2; exit 1;; esac\n' if refuse_native else ""
    script.write_text(f'#!/bin/sh\necho "$*" >> "{log}"\n{refuse}exec {shutil.which("cc")} "$@"\n')
    script.chmod(script.stat().st_mode | stat.S_IXUSR)
    return script, log


def _square():
    x = ca.SX.sym("x")
    return ca.Function("square", [x], [x * x])


@pytest.fixture
def cache(tmp_path, monkeypatch):
    folder = tmp_path / "cache"
    monkeypatch.setenv("TOPTRAY_CACHE", str(folder))
    return folder


def test_the_cache_key_names_the_cpu():
    src = _square().serialize().encode()
    a, b = comp.library_name("f", src, "flags: avx2"), comp.library_name("f", src, "flags: avx512f")
    portable = comp.library_name("f", src, None)
    assert len({a, b, portable}) == 3  # a library built for one CPU is never found by another
    assert comp.library_name("f", src, "flags: avx2") == a  # and found again by the same one


@pytest.mark.parametrize("cpu", ["flags: test-cpu", None])
def test_native_code_only_where_the_cpu_is_known(tmp_path, cache, monkeypatch, cpu):
    cc, log = _wrapper(tmp_path, refuse_native=False)
    monkeypatch.setenv("CC", str(cc))
    monkeypatch.setattr(comp, "cpu_identity", lambda: cpu)
    (fn,) = comp.compiled([_square()])
    assert float(fn(3.0)) == 9.0
    calls = log.read_text().splitlines()
    assert len(calls) == 1
    assert ("-march=native" in calls[0].split()) == (cpu is not None)
    assert [p.name for p in cache.glob("*.so")] == [comp.library_name("square", _square().serialize().encode(), cpu)]


def test_a_compiler_without_native_code_builds_the_portable_library(tmp_path, cache, monkeypatch):
    cc, log = _wrapper(tmp_path, refuse_native=True)
    monkeypatch.setenv("CC", str(cc))
    monkeypatch.setattr(comp, "cpu_identity", lambda: "flags: test-cpu")
    (fn,) = comp.compiled([_square()])
    assert float(fn(-4.0)) == 16.0
    calls = [c.split() for c in log.read_text().splitlines()]
    assert len(calls) == 2 and "-march=native" in calls[0] and "-march=native" not in calls[1]
    # loaded from the cache afterwards: no compiler call
    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))
    (again,) = comp.compiled([_square()])
    assert float(again(2.0)) == 4.0 and len(log.read_text().splitlines()) == 2


def test_a_cached_library_is_loaded_without_building_its_function(tmp_path, cache, monkeypatch):
    """cached_or_compiled: the key stands for the function, so a cache hit neither builds the
    function (build() is not called) nor compiles; another key builds and compiles again."""
    cc, log = _wrapper(tmp_path, refuse_native=False)
    monkeypatch.setenv("CC", str(cc))
    built = []

    def build():
        built.append(1)
        return [_square()]

    comp.cached_or_compiled(["square"], [b"key 1"], build)
    (again,) = comp.cached_or_compiled(["square"], [b"key 1"], build)
    assert float(again(5.0)) == 25.0 and built == [1] and len(log.read_text().splitlines()) == 1
    comp.cached_or_compiled(["square"], [b"key 2"], build)
    assert built == [1, 1] and len(log.read_text().splitlines()) == 2
    with pytest.raises(ValueError, match="square"):  # build() must make the functions named
        comp.cached_or_compiled(["cube"], [b"key 3"], build)
