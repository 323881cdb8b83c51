"""Run a solver call with a wall-clock deadline, in a forked child process.

Some solvers can stop making progress inside one iteration (fatrop was seen to spend minutes
in iteration 24 of a tightening re-solve of the paper's experiment at N = 6, with the
regularisation at 1e5), where their own iteration and time limits are never reached. A forked
child inherits the built solver (copy-on-write, no rebuild), runs the call and sends back the
pickled result through a pipe; the parent waits at most ``seconds`` and kills it otherwise.
A crash of the solver in the child is reported instead of taking the process down.

Where ``os.fork`` is unavailable (Windows) the call runs in-process without a deadline.
"""

from __future__ import annotations

import os
import pickle
import select
import signal
import time


class DeadlineExceeded(RuntimeError):
    """The call did not return within its deadline (the child was killed)."""


def call_with_deadline(fn, seconds: float):
    """``fn()`` with at most ``seconds`` of wall time; its result must be picklable.

    Raises :class:`DeadlineExceeded` on time-out, ``RuntimeError`` if the child died or
    raised (with the child's exception text)."""
    if not hasattr(os, "fork"):  # pragma: no cover - non-POSIX
        return fn()
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # child: never return into the caller's stack
        code = 0
        try:
            os.close(r)
            try:
                payload = pickle.dumps(("ok", fn()), protocol=pickle.HIGHEST_PROTOCOL)
            except BaseException as exc:  # noqa: BLE001 - reported to the parent
                payload = pickle.dumps(("error", f"{type(exc).__name__}: {exc}"))
            with os.fdopen(w, "wb") as f:
                f.write(payload)
        except BaseException:  # noqa: BLE001
            code = 1
        finally:
            os._exit(code)
    os.close(w)
    deadline = time.monotonic() + seconds
    chunks = []
    try:
        with os.fdopen(r, "rb", buffering=0) as f:
            while True:
                left = deadline - time.monotonic()
                if left <= 0:
                    os.kill(pid, signal.SIGKILL)
                    raise DeadlineExceeded(f"no result within {seconds:g} s")
                ready, _, _ = select.select([f], [], [], left)
                if ready:
                    data = f.read(1 << 20)
                    if not data:
                        break
                    chunks.append(data)
    finally:
        os.waitpid(pid, 0)
    if not chunks:
        raise RuntimeError("the solver process died without a result")
    kind, value = pickle.loads(b"".join(chunks))
    if kind == "error":
        raise RuntimeError(value)
    return value
