"""The push study (fuzzyctl.studies.pushes): the bisection brackets the largest recovered
push, and "recovered" is the verdict's (tracking again), not "did not fall"."""

from __future__ import annotations

import numpy as np
import pytest

from fuzzyctl.studies import pushes
from fuzzyctl.studies.pushes import CASES, PushCase, largest_push, try_push

CASE = PushCase("test", "ex1_pendulum", "pole", (1.0, 0.0, 0.0), 0.05)


def _fake(recovers):
    def try_it(case, controller, impulse):
        ok = recovers(impulse)
        return {"impulse": impulse, "recovered": ok, "summary": "" if ok else "failed",
                "detail": "", "peak_error": 0.0}, f"trajectory at {impulse}"
    return try_it


def test_the_bisection_brackets_the_threshold_within_its_tolerance(monkeypatch):
    monkeypatch.setattr(pushes, "try_push", _fake(lambda j: j <= 0.3141))
    r = largest_push(CASE, "afbc", steps=5)
    assert r["low"] <= 0.3141 < r["high"]
    # doubling 0.05 -> 0.4 (0.2 recovered), then 5 bisections of [0.2, 0.4]
    assert r["high"] - r["low"] == pytest.approx(0.2 / 2**5) == r["tolerance"]
    assert r["trajectory"] == f"trajectory at {r['low']}" and r["note"] == ""
    assert len(r["tried"]) == 1 + 4 + 5  # J = 0, the doublings, the bisections


def test_a_first_push_not_recovered_is_bisected_below_it(monkeypatch):
    monkeypatch.setattr(pushes, "try_push", _fake(lambda j: j <= 0.01))
    r = largest_push(CASE, "afbc", steps=3)
    assert (r["low"], r["high"]) == (0.00625, 0.0125)  # [0, 0.05] halved 3 times


def test_no_push_and_every_push_are_reported(monkeypatch):
    monkeypatch.setattr(pushes, "try_push", _fake(lambda j: False))
    assert largest_push(CASE, "afbc")["note"] == "does not track without a push"
    monkeypatch.setattr(pushes, "try_push", _fake(lambda j: True))
    r = largest_push(CASE, "afbc")
    assert r["high"] is None and "every push up to 6.4 N s" in r["note"]  # 0.05 * 2^7


def test_recovering_means_tracking_again_not_just_standing():
    """AFBC keeps the pole up after a 0.3 N s push but does not track again within the
    judged window: not recovered (the verdict's lost_tracking); a small push is."""
    record, traj = try_push(CASES[0], "afbc", 0.3)
    assert traj.success and np.all(np.abs(traj.x[:, 0]) < 0.5)  # completed, standing
    assert not record["recovered"] and "lost_tracking" in record["summary"]
    assert try_push(CASES[0], "afbc", 0.02)[0]["recovered"]
