"""Typed errors. The CLI maps InvalidInput to exit code 2 and Infeasible (with SolverFailed) to exit code 3."""


class ToptrayError(Exception):
    """Base class of toptray's own errors; the message is one line meant for a user."""


class InvalidInput(ToptrayError, ValueError):
    """A value given by the user is out of its domain (names the value)."""


class Infeasible(ToptrayError):
    """No plan exists for the task, or none was found that passes the check (says why)."""


class SolverFailed(Infeasible):
    """The optimizer returned no usable iterate (a crash, a deadline, non-finite values): no
    plan, and no claim that none exists. A subclass of :class:`Infeasible`, so exit code 3 as
    well; :func:`toptray.plan` reports it as FAILED, not INFEASIBLE, with the planner's
    ``info`` (its solves, statuses and iterations)."""

    def __init__(self, message: str, info: dict | None = None):
        super().__init__(message)
        self.info = info or {}
