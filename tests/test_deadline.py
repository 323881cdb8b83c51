"""A solver call with a wall-clock deadline (forked child): result, time-out, crash."""

import os
import time

import numpy as np
import pytest

from toptray import Status, paper_task, plan
from toptray.deadline import DeadlineExceeded, call_with_deadline

pytestmark = pytest.mark.skipif(not hasattr(os, "fork"), reason="needs os.fork")


def test_result_comes_back():
    out = call_with_deadline(lambda: {"x": np.arange(200_000.0)}, 30)  # larger than a pipe buffer
    assert out["x"][-1] == 199_999.0


def test_stalled_call_is_killed_at_the_deadline():
    t0 = time.monotonic()
    with pytest.raises(DeadlineExceeded):
        call_with_deadline(lambda: time.sleep(30), 0.5)
    assert time.monotonic() - t0 < 10  # killed, not waited for


def test_exception_and_hard_crash_are_reported():
    with pytest.raises(RuntimeError, match="ZeroDivisionError"):
        call_with_deadline(lambda: 1 / 0, 30)
    with pytest.raises(RuntimeError, match="died"):
        call_with_deadline(lambda: os._exit(7), 30)


def test_fatrop_past_its_deadline_is_a_loud_failure(monkeypatch, capsys, tmp_path):
    """A stalled fatrop solve never becomes a plan: every round times out, the result is
    failed with the solver's status, and the CLI exits 3 without an output file."""
    import toptray.ocp as ocp
    from toptray import cli

    monkeypatch.setattr(ocp, "FATROP_DEADLINE", 1e-4)
    res = plan(paper_task(), "optimal", solver="fatrop")
    assert not res.ok and res.trajectory is None and res.status is Status.FAILED
    assert "deadline exceeded" in res.message
    out = tmp_path / "never.csv"
    assert cli.main(["plan", "--solver", "fatrop", "--out", str(out)]) == 3
    assert not out.exists()
    assert "deadline exceeded" in capsys.readouterr().err
