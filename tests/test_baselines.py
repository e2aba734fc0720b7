"""The multi-joint baselines (issue 12): computed torque on MuJoCo's inverse dynamics is the
exact model, so from a start on the reference its error stays at the integration's
round-off; independent PD lags; the table and the figure are written."""

from __future__ import annotations

import numpy as np

from fuzzyctl.analysis.metrics import compute_metrics
from fuzzyctl.config.spec import load_experiment
from fuzzyctl.studies.baselines import baselines_table, run_controller, with_payload


def test_computed_torque_with_the_exact_model_tracks_to_discretisation_error():
    cfg = load_experiment("robots/two_link_arm", ("simulation.duration=3.0",))
    for config in (cfg, with_payload(cfg, "link2")):  # exact for the payload too
        traj = run_controller(config, "computed_torque")
        assert traj.success and traj.meta["engine"] == "callback"
        assert np.max(np.abs(traj.error)) < 2e-3, np.max(np.abs(traj.error))
        # the applied torque is what the exact model needs: well inside the limits
        assert np.max(np.abs(traj.u[:, 1])) < 10.0
    pd = run_controller(cfg, "pd")
    assert pd.success and np.max(np.abs(pd.error)) > 10 * np.max(np.abs(traj.error))


def test_the_table_has_one_row_per_run_with_iae_per_joint():
    cfg = load_experiment("robots/two_link_arm", ("simulation.duration=1.0",))
    metrics = compute_metrics(run_controller(cfg, "pd"), transient=0.5)
    row = {"robot": "two_link_arm", "variant": "nominal", "controller": "pd",
           "iae": {n: m["iae"] for n, m in metrics["joints"].items()},
           "max_u": {n: m["max_control"] for n, m in metrics["joints"].items()},
           "saturation": metrics["saturation_fraction"], "success": metrics["success"],
           "summary": metrics["summary"]}
    table = baselines_table([row])
    assert table.count("\n") == 3 and "| two_link_arm | nominal | pd |" in table
