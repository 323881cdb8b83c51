"""CasADi functions compiled to machine code with the system's C compiler, cached on disk.

Used by the robot NLP (below) and, with ``compile``, by the tray-level NLP
(:data:`toptray.ocp.COMPILED_TRAY_FUNCTIONS`: four small stage functions, compiled in about
2.5 s, 10-15 % off its NLP time).

The robot NLP's stage Hessian and stage Jacobian (:mod:`toptray.robot.ocp`) are large SX
graphs (~430k and ~120k instructions for the Panda) that IPOPT evaluates for every stage at
every iteration. Compiled with ``cc -O1`` they run 3x and 6x faster than CasADi's virtual
machine (measured on the paper's experiment; with them the stage functions of the constraint
values, :data:`toptray.robot.ocp.COMPILED_FUNCTIONS`), but compiling takes 40-70 s (see NATIVE_FLAGS),
so the shared libraries are kept in a cache folder, named by a hash of what determines the
functions (for the robot NLP the serialized stage functions they are derived from and the code
deriving them, :func:`toptray.stagewise.derivation_key`: a plan that finds them cached builds
neither their expression graphs, 0.3 s, nor their C source, 1.25 s), the compiler flags, the
CasADi version and, where the code is built for this CPU's instruction set
(:data:`NATIVE_FLAGS`), the CPU's identity: the same robot, tray offset and mesh shape compile
once per CPU type (the object on the tray is a parameter of the NLP), and a library built for
one CPU is never loaded on another that shares the cache folder.

Cache folder: ``$TOPTRAY_CACHE`` or ``~/.cache/toptray``. Compiler: ``$CC`` or ``cc``.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import casadi as ca

#: compiler flags: -O1 is 3x faster than CasADi's VM on the stage Hessian; -O0 compiles in a
#: fifth of the time but runs no faster than the VM; -O2 and above compile much longer (-O2 had
#: not finished after 10 minutes; clang -O2 took 6 minutes and ran no faster). No contraction of
#: a multiplication and an addition into one fused operation (-ffp-contract=off): the compiled
#: functions give CasADi's values bit for bit (one operation per statement, in the VM's order,
#: with the same libm), so a plan is the same with and without them (measured on the paper's
#: experiment: the same 98 iterations and T*, the Hessian and Jacobian equal at random points)
FLAGS = ("-O1", "-ffp-contract=off", "-shared", "-fPIC")
#: tried first where the CPU can be identified (:func:`cpu_identity`): code for this CPU's
#: instruction set. Measured on the paper's experiment (Xeon with AVX-512, -O1): the stage
#: Hessian 0.569 -> 0.489 ms per stage, the robot NLP 2.02 -> 1.90 s (medians of 4, interleaved),
#: the same iterates and T* to the last digit; -mtune=native alone gained nothing (0.595 ms),
#: -mavx2 -mfma 0.563 ms; compiling the paper experiment's two functions took 37 s instead of
#: 68 s. A compiler that rejects the flag compiles without it.
NATIVE_FLAGS = ("-march=native",)


class CompileError(RuntimeError):
    """The C compiler is missing or failed; the message says which and why."""


def cache_dir() -> Path:
    return Path(os.environ.get("TOPTRAY_CACHE") or Path.home() / ".cache" / "toptray")


@contextlib.contextmanager
def building_in_cache():
    """A temporary folder in the cache (made if missing) to build a library in: an OSError
    there (a cache that cannot be written, a full disk) is a :class:`CompileError` naming the
    folder, so that it is handled as a failed compile (the defaults fall back, an explicit
    request gives exit 2), not reported as some other file's failure."""
    folder = cache_dir()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=folder) as tmp:
            yield Path(tmp)
    except OSError as exc:
        raise CompileError(f"cannot build in the cache folder {folder} ({exc})") from exc


def cpu_identity() -> str | None:
    """The CPU's model and instruction-set flags (of the first processor in /proc/cpuinfo), or
    None where they cannot be read (then no library is built for the CPU's own instruction set)."""
    try:
        text = Path("/proc/cpuinfo").read_text(errors="replace")
    except OSError:
        return None
    first = text.split("\n\n", 1)[0]
    keys = ("vendor_id", "model name", "flags", "Features", "CPU implementer", "CPU part")  # x86, Arm
    lines = sorted(line.strip() for line in first.splitlines() if line.split(":", 1)[0].strip() in keys)
    return "\n".join(lines) or None


def library_name(fn_name: str, key: bytes, cpu: str | None) -> str:
    """The cache file of a function determined by ``key`` (its serialized graph, or what the
    graph is made from): a hash of the key, the flags, the CasADi version and the CPU (``None``:
    the portable build)."""
    key = key + " ".join(FLAGS).encode() + ca.__version__.encode()
    if cpu is not None:
        key += " ".join(NATIVE_FLAGS).encode() + cpu.encode()
    return f"{fn_name}_{hashlib.sha256(key).hexdigest()[:20]}.so"


def _source(fn: ca.Function, folder: str) -> Path:
    cg = ca.CodeGenerator(f"{fn.name()}.c", {"with_header": False})
    cg.add(fn)
    cg.generate(folder + os.sep)
    return Path(folder) / f"{fn.name()}.c"


def compiled(functions: list[ca.Function]) -> list[ca.Function]:
    """The same functions, evaluated by compiled code: loaded from the cache (each named by its
    own serialized graph), or compiled into it first (in parallel, one compiler process per
    function; one line on stderr says so). Raises :class:`CompileError`."""
    return cached_or_compiled([fn.name() for fn in functions], [fn.serialize().encode() for fn in functions],
                              lambda: functions)


def _libraries(names: list[str], keys: list[bytes]) -> list[Path]:
    """The cache files of the functions ``names`` determined by ``keys`` on this CPU."""
    cpu = cpu_identity()
    return [cache_dir() / library_name(name, key, cpu) for name, key in zip(names, keys)]


def cached(names: list[str], keys: list[bytes]) -> list[ca.Function] | None:
    """The compiled functions ``names`` (each determined by its ``keys`` entry, as in
    :func:`cached_or_compiled`) if all their libraries are in the cache and load, else None:
    never compiles."""
    libraries = _libraries(names, keys)
    if not all(lib.exists() for lib in libraries):
        return None
    try:
        return [ca.external(name, str(lib)) for name, lib in zip(names, libraries)]
    except RuntimeError:  # a library that does not load (truncated, another CasADi): as if missing
        return None


def cached_or_compiled(names: list[str], keys: list[bytes], build) -> list[ca.Function]:
    """The compiled functions ``names``, each fully determined by its ``keys`` entry (bytes: the
    serialized graph, or whatever the graph is made from), loaded from the cache; should one of
    them be missing, ``build()`` makes the functions (the same names, in order) and they are
    compiled into the cache first. So a plan that finds them cached does not build their
    expression graphs at all. Raises :class:`CompileError`."""
    folder = cache_dir()
    cc = os.environ.get("CC", "cc")
    native = NATIVE_FLAGS if cpu_identity() is not None else ()
    libraries = _libraries(names, keys)
    if all(lib.exists() for lib in libraries):
        return [ca.external(name, str(lib)) for name, lib in zip(names, libraries)]
    functions = build()
    if [fn.name() for fn in functions] != list(names):
        raise ValueError(f"build() made {[fn.name() for fn in functions]}, not {list(names)}")
    jobs = []
    with building_in_cache() as tmp:
        for fn, lib in zip(functions, libraries):
            if not lib.exists():
                src = _source(fn, str(tmp))
                part = Path(tmp) / lib.name
                jobs.append((_start(cc, [*native, *FLAGS], src, part), src, part, lib))
        if jobs:
            print(f"toptray: compiling {', '.join(lib.name for *_, lib in jobs)} into {folder} "
                  "(once: seconds for the tray-level NLP's, about a minute for the robot NLP's)", file=sys.stderr, flush=True)
        for proc, src, part, lib in jobs:
            _, err = proc.communicate()
            if proc.returncode != 0 and native:
                # a compiler without -march=native (or not for this CPU): the portable build,
                # still under the CPU's name (it runs on this CPU)
                proc = _start(cc, list(FLAGS), src, part)
                _, err = proc.communicate()
            if proc.returncode != 0:
                raise CompileError(f"{cc} failed on {lib.name}: {err.strip()[:200]}")
            os.replace(part, lib)  # atomic: a concurrent planner sees the whole library or none
    return [ca.external(name, str(lib)) for name, lib in zip(names, libraries)]


#: the "if-possible" compiles that failed in this process (names, key, cache folder, compiler)
_IF_POSSIBLE_FAILED: set = set()


def stage_library(names: list[str], key: bytes, derivatives: str, build) -> dict | None:
    """The functions ``names`` (all determined by ``key``) as compiled code, by name, for an NLP's
    ``derivatives`` setting: "compiled" loads them, compiling them into the cache first if needed
    (:func:`cached_or_compiled`); "if-possible" the same where that works, else None (no working
    compiler, or a library that does not load); "cached" loads them only if all are cached
    (:func:`cached`), else None; anything else: None (CasADi's evaluation). Raises
    :class:`CompileError` ("compiled" only)."""
    if derivatives not in ("compiled", "if-possible", "cached"):
        return None
    keys = [key] * len(names)
    if derivatives == "cached":
        found = cached(names, keys)
    elif derivatives == "if-possible":
        failed = (tuple(names), key, str(cache_dir()), os.environ.get("CC", "cc"))
        if failed in _IF_POSSIBLE_FAILED:  # (tried in this process already: not once per NLP)
            return None
        try:
            found = cached_or_compiled(names, keys, build)
        except (CompileError, RuntimeError):  # (RuntimeError: CasADi could not load a library)
            _IF_POSSIBLE_FAILED.add(failed)
            found = None
    else:
        found = cached_or_compiled(names, keys, build)
    return None if found is None else dict(zip(names, found))


def _start(cc: str, flags: list, src: Path, out: Path, libs: tuple = ()) -> subprocess.Popen:
    """The compiler process building ``out`` from ``src`` (linked with ``libs``, e.g. "-lm");
    :class:`CompileError` if ``cc`` cannot be started."""
    try:
        return subprocess.Popen([cc, *flags, str(src), "-o", str(out), *libs], stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE, text=True)
    except OSError as exc:
        raise CompileError(f"no C compiler {cc!r} ({exc})") from exc


def renamed(fn: ca.Function, name: str) -> ca.Function:
    """The SX function ``fn`` under another name: the same expression graph, so its compiled
    code gives the same values (the C symbol is the name; "step" is also a libc function's)."""
    args = fn.sx_in()
    return ca.Function(name, args, fn.call(args), fn.name_in(), fn.name_out())
