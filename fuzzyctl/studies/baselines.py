"""Decentralised AFBC against two classic arm controllers on the same trajectories (issue 12).

* **computed torque** with MuJoCo's own inverse dynamics as the exact model:
  tau = mj_inverse(q, q', q_d'' + K_d (q_d' - q') + K_p (q_d - q)), i.e. M(q) v + C q' + G
  less the passive forces, friction included (MuJoCo's soft constraints invert exactly),
  on the model of the run itself (a payload included): the best a model-based law can do;
* **independent-joint PD**: u_j = K_p,j (q_d - q) + K_d,j (q_d' - q'), no model;
* the paper's law on every joint (decentralised AFBC, :mod:`fuzzyctl.laws.decentralised`),
  as derived for the robot (:mod:`fuzzyctl.config.robot_spec`: carried over to each joint's input
  gain, k_1 from the control period, the y_m' feedforward) and with the paper's Ex. 1
  constants as printed (``afbc_paper``: alpha_1 = -8 z_1, no feedforward, u's gains for the
  paper's pendulum, the derived memberships): what the derivation changes.

Gains: a closed-loop bandwidth of :data:`BANDWIDTH` rad/s, critically damped: computed
torque K_p = w^2, K_d = 2 w on every joint; PD scaled by each joint's own inertia M_jj at x0
(K_p = M_jj w^2, K_d = 2 M_jj w, from ``mj_fullM``): what tuning one joint at a time
gives. Each runs nominal and with :data:`PAYLOAD` more mass on the arm's last link that
has any (:data:`ROBOTS`). Both baselines are Python laws on the MuJoCo callback engine
(the same sample step, noise, limits and verdicts); AFBC runs compiled.

:func:`write_baselines` writes ``baselines.md`` (one table: IAE per joint, max |u|,
saturation, verdict), ``baselines.json`` and ``baselines.png`` (per joint, the three
controllers on the JACO with the payload).
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import mujoco
import numpy as np

from fuzzyctl.analysis.metrics import compute_metrics
from fuzzyctl.config.experiment import ExperimentConfig
from fuzzyctl.config.spec import load_experiment
from fuzzyctl.core.io import write_json, write_text
from fuzzyctl.laws.protocol import JointShape, LawOutput
from fuzzyctl.plants.mujoco.callback import callbacks_suspended
from fuzzyctl.plants.mujoco.plant import JointsPlant
from fuzzyctl.plants.mujoco.variants import parse_overrides
from fuzzyctl.runner import cached_model, mujoco_plant, rollout_mujoco
from fuzzyctl.sim.trajectory import Trajectory

BANDWIDTH = 10.0
"""Closed-loop natural frequency w (rad/s) of both baselines."""
PAYLOAD = 1.3
"""The payload variant: the last link's mass (and inertia) times this (+30 %)."""
#: spec -> the last link that has mass (the JACO's b_6 is a 1e-9 kg ring: b_5 carries it)
ROBOTS = {"robots/two_link_arm": "link2", "robots/jaco_arm": "b_5"}
CONTROLLERS = ("afbc", "afbc_paper", "computed_torque", "pd")
#: Horizon (s) of quick runs; the full study uses each spec's own.
QUICK_HORIZON = 2.0


class _JointLaw:
    """A multi-joint law in Python on a :class:`JointsPlant` (one JointShape per joint)."""

    def __init__(self, plant: JointsPlant) -> None:
        self.plant = plant
        self.laws = tuple(JointShape(order) for order in plant.orders)
        self.order = plant.order
        self.n_adapted = 0
        starts = np.cumsum([0, *plant.orders])[:-1]
        self._q, self._qd = starts, starts + 1
        model = plant.model
        self._dofs = np.array([p.indices[1] for p in plant.plants])
        self._qadr = np.array([p.indices[0] for p in plant.plants])
        self._gear = np.array([model.actuator_gear[p.actuator_id, 0] for p in plant.plants])

    def initial_adaptive_state(self) -> np.ndarray:
        return np.zeros(0)

    def _errors(self, x: np.ndarray, refs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return refs[:, 0] - x[self._q], refs[:, 1] - x[self._qd]

    def _output(self, u: np.ndarray, x: np.ndarray, refs: np.ndarray) -> LawOutput:
        z = np.zeros(self.order)
        z[self._q], z[self._qd] = x[self._q] - refs[:, 0], x[self._qd] - refs[:, 1]
        return LawOutput(u, np.zeros(0), z)


class ComputedTorque(_JointLaw):
    """tau = mj_inverse at q_d'' + K_d e' + K_p e (module docstring); u_j = tau_j / gear_j.
    The other joints (not listed) are taken at ``qpos0``, at rest."""

    def __init__(self, plant: JointsPlant, bandwidth: float = BANDWIDTH) -> None:
        super().__init__(plant)
        self.kp, self.kd = bandwidth**2, 2.0 * bandwidth
        self._data = mujoco.MjData(plant.model)

    def __call__(self, t: float, x: np.ndarray, adaptive: np.ndarray, refs: np.ndarray
                 ) -> LawOutput:
        model, data = self.plant.model, self._data
        e, de = self._errors(x, refs)
        data.qpos[:] = model.qpos0
        data.qvel[:] = 0.0
        data.qacc[:] = 0.0
        data.qpos[self._qadr], data.qvel[self._dofs] = x[self._q], x[self._qd]
        data.qacc[self._dofs] = refs[:, 2] + self.kd * de + self.kp * e
        with callbacks_suspended():
            mujoco.mj_inverse(model, data)
        return self._output(data.qfrc_inverse[self._dofs] / self._gear, x, refs)


class IndependentPD(_JointLaw):
    """u_j = K_p,j e_j + K_d,j e_j', gains from each joint's inertia M_jj at ``x0``."""

    def __init__(self, plant: JointsPlant, x0: np.ndarray, bandwidth: float = BANDWIDTH
                 ) -> None:
        super().__init__(plant)
        data = mujoco.MjData(plant.model)
        plant.set_state(data, x0)
        full = np.zeros((plant.model.nv, plant.model.nv))
        mujoco.mj_fullM(plant.model, data, full)
        inertia = full[self._dofs, self._dofs] / self._gear  # per unit of ctrl
        self.kp, self.kd = inertia * bandwidth**2, 2.0 * inertia * bandwidth

    def __call__(self, t: float, x: np.ndarray, adaptive: np.ndarray, refs: np.ndarray
                 ) -> LawOutput:
        e, de = self._errors(x, refs)
        return self._output(self.kp * e + self.kd * de, x, refs)


def with_payload(config: ExperimentConfig, body: str, scale: float = PAYLOAD
                 ) -> ExperimentConfig:
    """``config`` with ``body``'s mass and inertia times ``scale`` (an override)."""
    overrides = parse_overrides({"bodies": [{"name": body, "mass_scale": scale}]})
    return dataclasses.replace(config, name=f"{config.name}_payload",
                               mujoco=dataclasses.replace(config.mujoco, overrides=overrides))


def with_feedforward(config: ExperimentConfig) -> ExperimentConfig:
    """``config`` with the y_m' feedforward in every joint's alpha_1."""
    joints = tuple(dataclasses.replace(j, afbc=dataclasses.replace(j.afbc, feedforward=True))
                   for j in config.mujoco.joints)
    return dataclasses.replace(config, mujoco=dataclasses.replace(config.mujoco,
                                                                  joints=joints))


# The baselines as controller factories (fuzzyctl.laws.controllers): a sweep or ``fuzzyctl run
# --controller`` names them "fuzzyctl.studies.baselines:computed_torque" and so on.


def computed_torque(config: ExperimentConfig, bandwidth: float = BANDWIDTH) -> ComputedTorque:
    """:class:`ComputedTorque` on the run's own model (its variant's payload included)."""
    return ComputedTorque(mujoco_plant(config, cached_model(config)), bandwidth)


def pd(config: ExperimentConfig, bandwidth: float = BANDWIDTH) -> IndependentPD:
    """:class:`IndependentPD`, its gains from the run's own model at ``x0``."""
    return IndependentPD(mujoco_plant(config, cached_model(config)),
                         np.asarray(config.x0, dtype=float), bandwidth)


def afbc_feedforward(config: ExperimentConfig):
    """Decentralised AFBC with the y_m' feedforward on every joint (:func:`with_feedforward`)."""
    return with_feedforward(config).build_controller()


def with_paper_constants(config: ExperimentConfig) -> ExperimentConfig:
    """``config`` with every joint's design the paper's Ex. 1 as printed (alpha_1 = -8 z_1,
    no feedforward, u's constants unscaled), its memberships kept."""
    from fuzzyctl.config.design import EX1_STEPS
    from fuzzyctl.core.data import from_data
    from fuzzyctl.laws.afbc import StepDesign

    def paper(afbc):
        first = dataclasses.replace(afbc.steps[0], k=EX1_STEPS[0]["k"])
        second = from_data(StepDesign, dict(EX1_STEPS[1]), where="afbc.steps.1")
        second = dataclasses.replace(second, memberships=afbc.steps[1].memberships)
        return dataclasses.replace(afbc, steps=(first, second), feedforward=False)

    joints = tuple(dataclasses.replace(j, afbc=paper(j.afbc)) for j in config.mujoco.joints)
    return dataclasses.replace(config, mujoco=dataclasses.replace(config.mujoco,
                                                                  joints=joints))


def afbc_paper(config: ExperimentConfig):
    """Decentralised AFBC with the paper's printed constants (:func:`with_paper_constants`)."""
    return with_paper_constants(config).build_controller()


_FACTORIES = {"afbc_feedforward": afbc_feedforward, "afbc_paper": afbc_paper,
              "computed_torque": computed_torque, "pd": pd}


def run_controller(config: ExperimentConfig, controller: str) -> Trajectory:
    """One run of ``controller`` (:data:`CONTROLLERS`) on a multi-joint spec; a run that
    stops early is returned as it is (its verdict says so)."""
    from fuzzyctl.errors import DivergenceError

    law = (config.build_controller() if controller == "afbc" else
           _FACTORIES[controller](config))
    try:
        return rollout_mujoco(config, law)
    except DivergenceError as error:
        return error.trajectory


def _row(robot: str, variant: str, controller: str, metrics: dict) -> dict:
    joints = metrics["joints"]
    return {
        "robot": robot, "variant": variant, "controller": controller,
        "iae": {name: m["iae"] for name, m in joints.items()},
        "max_u": {name: m["max_control"] for name, m in joints.items()},
        "saturation": metrics["saturation_fraction"], "success": metrics["success"],
        "switching": max(m["chattering_hz"] for m in joints.values()),
        "summary": metrics["summary"],
    }


def baseline_rows(*, quick: bool = False) -> tuple[list[dict], dict[str, Trajectory]]:
    """Every (robot, nominal / payload, controller) run's row, and the JACO payload runs."""
    rows, shown = [], {}
    overrides = (f"simulation.duration={QUICK_HORIZON}",) if quick else ()
    for spec, body in ROBOTS.items():
        nominal = load_experiment(spec, overrides)
        for variant, config in (("nominal", nominal),
                                (f"+{PAYLOAD - 1:.0%} payload", with_payload(nominal, body))):
            for controller in CONTROLLERS:
                traj = run_controller(config, controller)
                rows.append(_row(nominal.name, variant, controller, compute_metrics(traj)))
                if spec == "robots/jaco_arm" and variant != "nominal":
                    shown[controller] = traj
    return rows, shown


def baselines_table(rows: list[dict]) -> str:
    """The markdown table: IAE per joint (rad s), max |u| per joint, saturation, verdict."""
    out = ["| robot | variant | controller | IAE per joint (rad s) | sum | max abs(u) per "
           "joint | saturation | sign changes /s | verdict |",
           "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        iae = list(r["iae"].values())
        sat = "" if r["saturation"] is None else f"{100 * r['saturation']:.0f} %"
        out.append(
            f"| {r['robot']} | {r['variant']} | {r['controller']} | "
            + ", ".join(f"{v:.3g}" for v in iae) + f" | {sum(iae):.3g} | "
            + ", ".join(f"{v:.3g}" for v in r["max_u"].values())
            + f" | {sat} | {r.get('switching', 0.0):.3g} | {r['summary']} |")
    return "\n".join(out) + "\n"


def write_baselines(out: Path, *, quick: bool = False) -> dict:
    """Run the study into ``out``: baselines.md, baselines.json, baselines.png."""
    from fuzzyctl.outputs.plots import plot_joints, save_figure

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    rows, shown = baseline_rows(quick=quick)
    table = baselines_table(rows)
    seconds = time.perf_counter() - started
    write_text(out / "baselines.md", "# Decentralised AFBC against computed torque "
               "(mj_inverse) and independent-joint PD\n\n" + table
               + f"\nBandwidth {BANDWIDTH:g} rad/s for both baselines; payload: the last "
               f"link's mass x {PAYLOAD:g}; {seconds:.0f} s.\n")
    write_json(out / "baselines.json", {"rows": rows, "bandwidth": BANDWIDTH,
                                        "payload": PAYLOAD, "quick": quick})
    fig = plot_joints(shown, title=f"JACO, +{PAYLOAD - 1:.0%} payload on the last link: "
                      "decentralised AFBC (derived, the paper's constants), computed torque, "
                      "independent PD")
    save_figure(fig, out / "baselines.png")
    return {"rows": rows, "table": table, "seconds": seconds}
