"""Solver calls in forked child processes: with a wall-clock deadline, or alongside the caller.

Some solvers can stop making progress inside one iteration (fatrop was seen to spend minutes
in iteration 24 of a tightening re-solve of the paper's experiment at N = 6, with the
regularisation at 1e5), where their own iteration and time limits are never reached. A forked
child inherits the built solver (copy-on-write, no rebuild), runs the call and sends back the
pickled result through a pipe; the parent waits at most ``seconds`` and kills it otherwise.
A crash of the solver in the child is reported instead of taking the process down.

Where ``os.fork`` is unavailable (Windows) the call runs in-process without a deadline.

The same child (:class:`ForkedCall`) also runs a solve the caller may need next while the caller
solves another (:class:`toptray.planners.optimal.SpeculativeStart`): the child computes from the
process as it was at the fork, so its result is the caller's own, and it is killed if not needed.

IPOPT itself checks a Python callback between its iterations (:class:`IterationDeadline`): a
solve that keeps iterating is stopped there at a deadline, and its last iterate is kept.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import select
import signal
import time
import warnings

import casadi as ca


class DeadlineExceeded(RuntimeError):
    """The call did not return within its deadline (the child was killed)."""


class ForkedCall:
    """``fn()`` running in a forked child from construction on; :meth:`result` waits for its
    (pickled) return value, :meth:`cancel` kills it. The child inherits the process as it was
    at the fork (built solvers included, copy-on-write), so it computes what the caller would
    compute in its place. Needs ``os.fork`` (:data:`FORK_AVAILABLE`)."""

    def __init__(self, fn):
        r, w = os.pipe()
        with warnings.catch_warnings():
            # Python >= 3.12 warns of fork() in a process with other threads (BLAS worker
            # threads, idle here): the child runs only ``fn``, in libraries that reset their
            # state after a fork (glibc's malloc, OpenBLAS: pthread_atfork), and leaves by os._exit
            warnings.filterwarnings("ignore", message=r".*multi-threaded.*fork", category=DeprecationWarning)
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
        self._pid, self._pipe = pid, os.fdopen(r, "rb", buffering=0)

    def result(self, seconds: float = float("inf")):
        """The child's return value, waiting at most ``seconds``. Raises :class:`DeadlineExceeded`
        on time-out (the child is killed), ``RuntimeError`` if the child died or raised (with the
        child's exception text)."""
        if self._pid is None:
            raise RuntimeError("the forked call was cancelled or its result taken")
        deadline = time.monotonic() + seconds
        chunks = []
        try:
            while True:
                left = deadline - time.monotonic()
                if left <= 0:
                    os.kill(self._pid, signal.SIGKILL)
                    raise DeadlineExceeded(f"no result within {seconds:g} s")
                ready, _, _ = select.select([self._pipe], [], [], min(left, 1e6))
                if ready:
                    data = self._pipe.read(1 << 20)
                    if not data:
                        break
                    chunks.append(data)
        finally:
            self._reap()
        if not chunks:
            raise RuntimeError("the forked process died without a result")
        kind, value = pickle.loads(b"".join(chunks))
        if kind == "error":
            raise RuntimeError(value)
        return value

    def cancel(self) -> None:
        """Kill the child (if it still runs) and forget it; a no-op once its result was taken."""
        if self._pid is not None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self._pid, signal.SIGKILL)
            self._reap()

    def _reap(self) -> None:
        self._pipe.close()
        os.waitpid(self._pid, 0)
        self._pid = None


FORK_AVAILABLE = hasattr(os, "fork")


def usable_cores() -> int:
    """The CPU cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def call_with_deadline(fn, seconds: float):
    """``fn()`` with at most ``seconds`` of wall time, in a forked child (:class:`ForkedCall`);
    its result must be picklable. In-process without a deadline where ``os.fork`` is unavailable.

    Raises :class:`DeadlineExceeded` on time-out, ``RuntimeError`` if the child died or
    raised (with the child's exception text)."""
    if not FORK_AVAILABLE:  # pragma: no cover - non-POSIX
        return fn()
    return ForkedCall(fn).result(seconds)


#: IPOPT's status of a solve stopped by :class:`IterationDeadline`
TIME_UP_STATUS = "User_Requested_Stop"


class IterationDeadline(ca.Callback):
    """An IPOPT ``iteration_callback`` that stops the solve once ``time.monotonic()`` passes
    :attr:`deadline` (status :data:`TIME_UP_STATUS`, with the last iterate as the solution); the
    default deadline (``inf``) never stops it; :meth:`within` sets it for one solve. One instance serves every solver
    of an NLP with ``nx`` variables, ``ng`` constraints and ``np_`` parameters (the sizes of the
    solver outputs it is called with); measured cost on the robot NLP: within the noise of its
    20 ms iterations."""

    def __init__(self, nx: int, ng: int, np_: int):
        ca.Callback.__init__(self)
        self.deadline = float("inf")
        self._sizes = {"x": nx, "lam_x": nx, "g": ng, "lam_g": ng, "p": np_, "lam_p": np_, "f": 1}
        self.construct("iteration_deadline", {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "stop"

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self._sizes[ca.nlpsol_out(i)], 1)

    def eval(self, arg):
        return [1 if time.monotonic() > self.deadline else 0]

    @contextlib.contextmanager
    def within(self, seconds: float):
        """The deadline ``seconds`` from now inside the block, none after it."""
        self.deadline = time.monotonic() + seconds
        try:
            yield
        finally:
            self.deadline = float("inf")
