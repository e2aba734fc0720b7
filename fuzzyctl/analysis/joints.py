"""The verdict of a multi-joint run: one joint's view of the trajectory (:func:`joint_view`),
the verdict of each joint (:func:`joint_verdicts`) and the run's from theirs
(:func:`combined_verdict`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from fuzzyctl.analysis.verdict import at_range_end, qpos_of, verdict
from fuzzyctl.sim.trajectory import Trajectory


def joint_view(traj: Trajectory, which: int | str) -> Trajectory:
    """Joint ``which`` of a multi-joint run as the verdict judges it: the
    :meth:`~fuzzyctl.sim.trajectory.Trajectory.joint` view with bounds that leave out the other
    listed joints (each is judged in its own view; the joints no controller sees stay in
    every view) and, for ``on_limit``, this joint's own range ends (from qpos) in place of
    the model-wide count of active limits."""
    view = traj.joint(which)
    bounds = view.meta.get("bounds")
    if not isinstance(bounds, Mapping):
        return view
    listed = {j["joint"] for j in traj.joints or ()} - {view.meta["joint"]}
    bounds = dict(bounds) | {"joints": [j for j in bounds["joints"]
                                        if j["name"] not in listed]}
    view.meta = view.meta | {"bounds": bounds}
    qpos = qpos_of(view)
    if view.limits is not None and qpos is not None:
        own = [j for j in bounds["joints"] if j["name"] == view.meta["joint"]]
        active, _ = at_range_end(qpos, own)
        view.limits = active.astype(np.int32)
    return view


def joint_verdicts(traj: Trajectory, *, transient: float | None = None
                   ) -> dict[str, dict[str, Any]]:
    """A multi-joint run's verdict per joint: :func:`~fuzzyctl.analysis.verdict.verdict` of each
    :func:`joint_view` against that joint's own bounds."""
    return {j["joint"]: verdict(joint_view(traj, i), transient=transient)
            for i, j in enumerate(traj.joints or ())}


def combined_verdict(per_joint: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """The run's verdict from its joints' (:func:`joint_verdicts`, or metrics carrying the
    verdict's fields): tracked only if every joint tracked, failed if any failed, else not
    judged; ``failed`` lists each joint's failures (criterion, t, detail, joint), earliest
    first; the summary names the joint that failed first."""
    failed = sorted(({**f, "joint": name} for name, v in per_joint.items()
                     for f in v["failed"]), key=lambda f: f["t"])
    statuses = [v.get("status", "tracked" if v["success"] else "failed")
                for v in per_joint.values()]
    if all(s == "tracked" for s in statuses):
        status, summary = "tracked", "tracked"
    elif failed or "failed" in statuses:
        status = "failed"
        f = failed[0] if failed else {"criterion": "failed", "t": 0.0, "joint": "?"}
        others = sorted({g["joint"] for g in failed} - {f["joint"]})
        more = f" (also: {', '.join(others)})" if others else ""
        summary = f"failed: joint {f['joint']!r}: {f['criterion']} at t = {f['t']:.3f} s{more}"
    else:
        status = "not judged"
        summary = next(v["summary"] for v in per_joint.values()
                       if v.get("status") == "not judged")
    saturation = [v["saturation_fraction"] for v in per_joint.values()
                  if v.get("saturation_fraction") is not None]
    return {
        "success": status == "tracked", "status": status,
        "summary": summary, "failed": failed,
        "saturation_fraction": max(saturation) if saturation else None,
        "chattering_hz": max((v["chattering_hz"] for v in per_joint.values()), default=0.0),
        "warnings": _joint_warnings(per_joint),
    }


def _joint_warnings(per_joint: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """Every joint's warnings with its name; one about a joint outside every controller's
    state (the same in every joint's view) once, without a name."""
    out: list[str] = []
    for name, v in per_joint.items():
        for w in v["warnings"]:
            shared = w.startswith(("passive joint ", "driven joint "))
            line = w if shared else f"joint {name!r}: {w}"
            if line not in out:
                out.append(line)
    return out
