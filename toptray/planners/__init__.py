"""Planners. Each takes a :class:`~toptray.model.Task` and returns ``(Trajectory, info)`` or
raises :class:`~toptray.errors.Infeasible`; :func:`toptray.plan` wraps them into a
:class:`~toptray.result.PlanResult` and checks the trajectory independently."""
