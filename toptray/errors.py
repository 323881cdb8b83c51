"""Typed errors. The CLI maps InvalidInput to exit code 2 and Infeasible to exit code 3."""


class ToptrayError(Exception):
    """Base class of toptray's own errors; the message is one line meant for a user."""


class InvalidInput(ToptrayError, ValueError):
    """A value given by the user is out of its domain (names the value)."""


class Infeasible(ToptrayError):
    """No plan exists for the task, or none was found that passes the check (says why)."""
