"""CasADi functions compiled to machine code with the system's C compiler, cached on disk.

The robot NLP's stage Hessian and stage Jacobian (:mod:`toptray.robot.ocp`) are large SX
graphs (~430k and ~120k instructions for the Panda) that IPOPT evaluates for every stage at
every iteration. Compiled with ``cc -O1`` they run 3x and 6x faster than CasADi's virtual
machine (measured on the paper's experiment), but compiling takes about a minute and a half,
so the shared libraries are kept in a cache folder, named by a hash of their C source, the
compiler flags and the CasADi version: the same robot, tray offset and mesh shape compile once
(the object on the tray is a parameter of the NLP).

Cache folder: ``$TOPTRAY_CACHE`` or ``~/.cache/toptray``. Compiler: ``$CC`` or ``cc``.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import casadi as ca

#: compiler flags: -O1 is 3x faster than CasADi's VM on the stage Hessian; -O0 compiles in a
#: fifth of the time but runs no faster than the VM; -O2 and above compile much longer
FLAGS = ("-O1", "-shared", "-fPIC")


class CompileError(RuntimeError):
    """The C compiler is missing or failed; the message says which and why."""


def cache_dir() -> Path:
    return Path(os.environ.get("TOPTRAY_CACHE") or Path.home() / ".cache" / "toptray")


def _source(fn: ca.Function, folder: str) -> Path:
    cg = ca.CodeGenerator(f"{fn.name()}.c", {"with_header": False})
    cg.add(fn)
    cg.generate(folder + os.sep)
    return Path(folder) / f"{fn.name()}.c"


def compiled(functions: list[ca.Function]) -> list[ca.Function]:
    """The same functions, evaluated by compiled code: loaded from the cache, or compiled into
    it first (in parallel, one compiler process per function; one line on stderr says so).
    Raises :class:`CompileError`."""
    folder = cache_dir()
    folder.mkdir(parents=True, exist_ok=True)
    cc = os.environ.get("CC", "cc")
    libraries, jobs = [], []
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        for fn in functions:
            src = _source(fn, tmp)
            digest = hashlib.sha256(src.read_bytes() + " ".join(FLAGS).encode() + ca.__version__.encode()).hexdigest()[:20]
            lib = folder / f"{fn.name()}_{digest}.so"
            libraries.append(lib)
            if not lib.exists():
                part = Path(tmp) / lib.name
                try:
                    proc = subprocess.Popen([cc, *FLAGS, str(src), "-o", str(part)], stdout=subprocess.DEVNULL,
                                            stderr=subprocess.PIPE, text=True)
                except OSError as exc:
                    raise CompileError(f"no C compiler {cc!r} ({exc})") from exc
                jobs.append((proc, part, lib))
        if jobs:
            print(f"toptray: compiling {', '.join(lib.name for _, _, lib in jobs)} into {folder} "
                  "(about a minute and a half, once)", file=sys.stderr, flush=True)
        for proc, part, lib in jobs:
            _, err = proc.communicate()
            if proc.returncode != 0:
                raise CompileError(f"{cc} failed on {lib.name}: {err.strip()[:200]}")
            os.replace(part, lib)  # atomic: a concurrent planner sees the whole library or none
    return [ca.external(fn.name(), str(lib)) for fn, lib in zip(functions, libraries)]
