"""What the paper never tested: its controllers on real physics (issue 3, item 5).

Every variant is the packaged model changed programmatically by
:mod:`fuzzyctl.variants` (no copied XML): dry friction and extra damping on the joints, the
cart's rail end stops as real contacts, actuator force / torque limits, a voltage limit,
pole and link mass and length +-30 %, and more sensor noise. Each (variant, controller)
pair runs on MuJoCo (:func:`fuzzyctl.sim.mujoco.rollout_mujoco`) and becomes one row:
bounded or not (and when it diverged), IAE, max |e| after the transient, max |u|, the
largest force the actuator really applied, and whether any contact occurred
(``data.ncon > 0`` after some physics step).

Controllers: the paper's AFBC, Wang's IAFC (Ex. 1 only: it is for second-order plants, the
arm with its motor is third order) and the ideal backstepping controller. The ideal one
keeps the NOMINAL analytic model: it is ideal for the nominal plant and cannot represent
friction or contacts, so every variant is a model error for it.

    from fuzzyctl.physics_table import write_physics_table
    write_physics_table("results/physics", quick=False)

writes ``physics_table.md``, ``.csv``, ``.json``, ``physics_table.png`` (heat map of IAE)
and ``manifest.json`` (configs, overrides, seeds, run metadata), each atomically. A run
that raises (a bad variant, a MuJoCo error) is recorded as ``failed`` with its error and
the others go on; a run that leaves its bounds is ``diverged`` with its partial metrics.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
import multiprocessing
import time
from collections.abc import Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from fuzzyctl.config import to_data
from fuzzyctl.errors import ConfigError, DivergenceError
from fuzzyctl.experiment import ExperimentConfig, load_experiment
from fuzzyctl.io import write_json, write_text
from fuzzyctl.laws import CONTROLLERS
from fuzzyctl.metrics import TRANSIENT, compute_metrics
from fuzzyctl.models import actuator_id
from fuzzyctl.mujoco_plant import build_variant_model, variant_config
from fuzzyctl.progress import progress_bar
from fuzzyctl.provenance import run_metadata
from fuzzyctl.sim.mujoco import rollout_mujoco
from fuzzyctl.tables import fmt, md_cell
from fuzzyctl.variants import ModelOverrides, parse_overrides

#: robot -> the paper example it runs.
ROBOTS = {"cartpole": "ex1_pendulum", "arm": "ex3_arm_tracking"}
#: Horizon (s) of quick runs (tests); the full table uses each experiment's own (20 s).
QUICK_HORIZON = 2.0
# max |e| is taken for t >= TRANSIENT (fuzzyctl.metrics); quick runs use half their horizon.
CONTROLLER_NAMES = {"afbc": "AFBC (paper)", "iafc": "IAFC (Wang)", "ideal": "ideal (nominal)"}


@dataclass(frozen=True)
class Variant:
    """One physical variant of one robot.

    Attributes:
        robot: ``"cartpole"`` (Ex. 1) or ``"arm"`` (Ex. 3): see :data:`ROBOTS`.
        name: short identifier, unique per robot.
        changed: what changed, in words and units (the table's "what changed").
        overrides: the model changes (:class:`fuzzyctl.variants.ModelOverrides`).
        settings: experiment overrides ``"section.key=value"`` (e.g. the noise variance).
        voltage_limit: armature voltage limit (V): the law's output is clipped to +-this
            (``rollout_mujoco(control_limit=...)``).
        quick: part of the quick subset.
    """

    robot: str
    name: str
    changed: str
    overrides: ModelOverrides = field(default_factory=ModelOverrides)
    settings: tuple[str, ...] = ()
    voltage_limit: float | None = None
    quick: bool = False

    def __post_init__(self) -> None:
        if self.robot not in ROBOTS:
            raise ConfigError(f"unknown robot {self.robot!r}; available: {', '.join(ROBOTS)}")
        if self.voltage_limit is not None and not (
                math.isfinite(self.voltage_limit) and self.voltage_limit > 0):
            raise ConfigError(f"voltage_limit must be finite and > 0, got {self.voltage_limit}")

    @property
    def experiment(self) -> str:
        return ROBOTS[self.robot]

    def config(self, *, horizon: float | None = None) -> ExperimentConfig:
        """The experiment with this variant's settings (and ``horizon`` if given), its
        ``[mujoco]`` step set to the variant's step when it has one."""
        settings = list(self.settings)
        if horizon is not None:
            settings.append(f"simulation.duration={horizon}")
        cfg = load_experiment(self.experiment, tuple(settings))
        return dataclasses.replace(cfg, mujoco=variant_config(cfg.mujoco, self.overrides))


def _v(robot: str, name: str, changed: str, overrides: Mapping | None = None, *,
       settings: tuple[str, ...] = (), voltage_limit: float | None = None,
       quick: bool = False) -> Variant:
    return Variant(robot, name, changed, parse_overrides(overrides, where=f"{robot}.{name}"),
                   settings, voltage_limit, quick)


def _stops(x: float | None) -> dict:
    """Both rail end stops made solid (conaffinity 2 meets the cart's contype 2); moved to
    x = -/+ ``x`` when given (the stops' centres; the cart is 0.4 m long, a stop 0.06 m)."""
    geoms = []
    for name, sign in (("stop_left", -1.0), ("stop_right", 1.0)):
        entry: dict[str, Any] = {"name": name, "conaffinity": 2}
        if x is not None:
            entry["pos"] = [sign * x, 0.0, 0.5]
        geoms.append(entry)
    return {"geoms": geoms}


VARIANTS: tuple[Variant, ...] = (
    # ---- Ex. 1 cart-pole: pole 0.1 kg, 2 l = 1 m; cart 1 kg; u = cart force (N); h = 0.01 s
    _v("cartpole", "nominal", "none: models/cartpole.xml as shipped", quick=True),
    _v("cartpole", "hinge_friction",
       "pole hinge dry friction 0 -> 0.01 N m (20 % of the gravity torque m g l sin(pi/30) "
       "= 0.051 N m at the reference's peak)",
       {"joints": [{"name": "pole_hinge", "frictionloss": 0.01}]}),
    _v("cartpole", "slider_friction",
       "cart slider dry friction 0 -> 1 N (mu = 0.09 of the cart-pole's weight 10.8 N)",
       {"joints": [{"name": "cart_slide", "frictionloss": 1.0}]}, quick=True),
    _v("cartpole", "hinge_damping", "pole hinge viscous damping 0 -> 0.01 N m s/rad",
       {"joints": [{"name": "pole_hinge", "damping": 0.01}]}),
    _v("cartpole", "slider_damping",
       "cart slider viscous damping 0 -> 1 N s/m (the uncontrolled cart drifts at m/s, so "
       "this force is of the order of u)",
       {"joints": [{"name": "cart_slide", "damping": 1.0}]}),
    _v("cartpole", "end_stops",
       "rail end stops at x = -/+2.4 m made solid (conaffinity 0 -> 2); Ex. 1 does not "
       "control the cart, which drifts into the left stop at about 2.9 s",
       _stops(None)),
    _v("cartpole", "end_stops_near",
       "end stops moved to x = -/+0.5 m and made solid: contact at about 1.6 s",
       _stops(0.5), quick=True),
    _v("cartpole", "force_limit",
       "cart force limited to -/+1.5 N (actuator forcerange; unlimited runs peak at 1.9-2.6 N)",
       {"actuators": [{"name": "cart_force", "forcerange": [-1.5, 1.5]}]}),
    _v("cartpole", "force_limit_tight", "cart force limited to -/+1 N (actuator forcerange)",
       {"actuators": [{"name": "cart_force", "forcerange": [-1.0, 1.0]}]}),
    _v("cartpole", "pole_mass_+30%", "pole mass 0.1 -> 0.13 kg (inertia x1.3, CoM kept)",
       {"bodies": [{"name": "pole", "mass_scale": 1.3}]}),
    _v("cartpole", "pole_mass_-30%", "pole mass 0.1 -> 0.07 kg (inertia x0.7, CoM kept)",
       {"bodies": [{"name": "pole", "mass_scale": 0.7}]}),
    _v("cartpole", "pole_length_+30%",
       "pole length 1 -> 1.3 m at fixed mass: CoM 0.5 -> 0.65 m from the hinge, inertia about "
       "the centre m L^2/12 0.00833 -> 0.01408 kg m^2",
       {"bodies": [{"name": "pole", "length_scale": 1.3}]}),
    _v("cartpole", "pole_length_-30%",
       "pole length 1 -> 0.7 m at fixed mass: CoM 0.5 -> 0.35 m, inertia about the centre "
       "0.00833 -> 0.00408 kg m^2",
       {"bodies": [{"name": "pole", "length_scale": 0.7}]}),
    _v("cartpole", "sensor_noise",
       "output noise variance 0 -> 1e-4 rad^2 (sigma 0.01 rad, a fresh sample every 0.01 s)",
       settings=("simulation.noise_variance=0.0001",)),
    _v("cartpole", "sensor_noise_high",
       "output noise variance 0 -> 1e-3 rad^2 (sigma 0.032 rad: the paper's level in Ex. 2-3)",
       settings=("simulation.noise_variance=0.001",)),
    # ---- Ex. 3 arm: D = 1 kg m^2, B = 1, N = 10 N m; Python DC motor; u = voltage; h = 1 ms
    _v("arm", "nominal",
       "none: models/one_link_arm.xml as shipped (noise variance 1e-3 rad^2, as printed)",
       quick=True),
    _v("arm", "hinge_friction", "shoulder dry friction 0 -> 0.5 N m (5 % of N = 10 N m)",
       {"joints": [{"name": "shoulder", "frictionloss": 0.5}]}),
    _v("arm", "damping", "shoulder viscous damping B 1 -> 2 N m s/rad",
       {"joints": [{"name": "shoulder", "damping": 2.0}]}),
    _v("arm", "torque_limit",
       "joint torque clamped to -/+5 N m (ctrlrange of joint_torque); the law still sees the "
       "motor's unclamped torque as x_3",
       {"actuators": [{"name": "joint_torque", "ctrlrange": [-5.0, 5.0]}]}),
    _v("arm", "voltage_limit",
       "armature voltage clipped to -/+12 V (the law's output saturated before the motor)",
       voltage_limit=12.0, quick=True),
    _v("arm", "link_mass_+30%",
       "link mass 1.077 -> 1.401 kg, inertia x1.3: D 1 -> 1.3 kg m^2, N 10 -> 13 N m",
       {"bodies": [{"name": "link", "mass_scale": 1.3}]}),
    _v("arm", "link_mass_-30%",
       "link mass 1.077 -> 0.754 kg, inertia x0.7: D 1 -> 0.7 kg m^2, N 10 -> 7 N m",
       {"bodies": [{"name": "link", "mass_scale": 0.7}]}),
    _v("arm", "link_length_+30%",
       "link scaled x1.3 at fixed mass: CoM 0.946 -> 1.230 m, D 1 -> 1.69 kg m^2, "
       "N 10 -> 13 N m",
       {"bodies": [{"name": "link", "length_scale": 1.3}]}),
    _v("arm", "link_length_-30%",
       "link scaled x0.7 at fixed mass: CoM 0.946 -> 0.662 m, D 1 -> 0.49 kg m^2, N 10 -> 7 N m",
       {"bodies": [{"name": "link", "length_scale": 0.7}]}),
    _v("arm", "sensor_noise", "output noise variance 1e-3 -> 1e-2 rad^2 (sigma 0.1 rad)",
       settings=("simulation.noise_variance=0.01",)),
)


# --------------------------------------------------------------------------- one run


def _finite(value: Any) -> float | None:
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def _base_row(variant: Variant, controller: str, horizon: float | None) -> dict[str, Any]:
    """A row with everything a run has not measured yet: a failed run, until it runs."""
    return {
        "robot": variant.robot, "experiment": variant.experiment, "variant": variant.name,
        "changed": variant.changed, "overrides": variant.overrides.summary(),
        "settings": list(variant.settings), "voltage_limit": variant.voltage_limit,
        "controller": controller, "model_used_by_law": (
            "nominal analytic model" if controller == "ideal" else "none (model-free)"),
        "status": "failed", "bounded": None, "t_diverged": None, "message": "",
        "error": None, "horizon": horizon, "t_reached": None, "iae": None, "iae_sum": None,
        "max_error_after_transient": None, "transient": None, "max_control": None,
        "max_actuator_force": None, "actuated_joint": None, "max_actuated_travel": None,
        "contacts": None, "contact_steps": None, "first_contact": None,
        "noise_variance": None, "seed": None, "wall_time": 0.0,
    }


def run_variant(variant: Variant, controller: str, *, horizon: float | None = None) -> dict:
    """Run one (variant, controller) pair on MuJoCo; never raises for a failing run.

    Returns:
        The table row (JSON-ready): ``status`` is ``"bounded"``, ``"diverged"`` (metrics of
        the partial run; ``t_diverged`` is the time of its last recorded sample, the step
        before the state left its bounds) or ``"failed"`` (``error`` says why).
    """
    row = _base_row(variant, controller, horizon)
    start = time.perf_counter()
    try:
        cfg = variant.config(horizon=horizon)
        row["horizon"] = cfg.simulation.duration
        row["noise_variance"] = cfg.simulation.noise_variance
        row["seed"] = cfg.simulation.seed
        model = build_variant_model(cfg.mujoco, variant.overrides)
        law = cfg.build_controller(controller)
        act = actuator_id(model, cfg.mujoco.actuator)
        qpos = None  # the actuated joint's qpos slot (MujocoPlant requires a joint actuator)
        if mujoco.mjtTrn(int(model.actuator_trntype[act])) in (
                mujoco.mjtTrn.mjTRN_JOINT, mujoco.mjtTrn.mjTRN_JOINTINPARENT):
            joint = int(model.actuator_trnid[act, 0])
            qpos = int(model.jnt_qposadr[joint])
            row["actuated_joint"] = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, joint)
        seen = {"steps": 0, "first": None, "force": 0.0, "travel": 0.0}

        def observe(_model: mujoco.MjModel, data: mujoco.MjData, _k: int) -> None:
            if data.ncon > 0:
                seen["steps"] += 1
                if seen["first"] is None:
                    seen["first"] = float(data.time)
            seen["force"] = max(seen["force"], abs(float(data.actuator_force[act])))
            if qpos is not None:
                seen["travel"] = max(seen["travel"], abs(float(data.qpos[qpos])))

        try:
            traj = rollout_mujoco(cfg, law, model=model, on_step=observe, engine="callback",
                                  control_limit=variant.voltage_limit)
        except DivergenceError as exc:
            traj = exc.trajectory
        transient = TRANSIENT if cfg.simulation.duration > TRANSIENT else (
            cfg.simulation.duration / 2)
        metrics = compute_metrics(traj, transient=transient,
                                  sample_period=cfg.printed_step)
        row.update({
            "status": "bounded" if traj.success else "diverged",
            "bounded": bool(traj.success),
            "t_diverged": None if traj.success else float(traj.t[-1]),
            "message": traj.message, "t_reached": float(traj.t[-1]),
            "iae": _finite(metrics["iae"]), "iae_sum": _finite(metrics["iae_sum"]),
            "max_error_after_transient": _finite(metrics["max_error_after_transient"]),
            "transient": transient, "max_control": _finite(metrics["max_control"]),
            "max_actuator_force": seen["force"],
            "max_actuated_travel": seen["travel"] if qpos is not None else None,
            "contacts": seen["steps"] > 0,
            "contact_steps": seen["steps"], "first_contact": seen["first"],
        })
    except Exception as exc:  # a failing run is recorded; the table goes on
        row["error"] = f"{type(exc).__name__}: {exc}"
        row["message"] = row["error"]
    row["wall_time"] = round(time.perf_counter() - start, 3)
    return row


def _run_job(job: tuple[Variant, str, float | None]) -> dict:
    variant, controller, horizon = job
    return run_variant(variant, controller, horizon=horizon)


# --------------------------------------------------------------------------- output






def _status(row: Mapping) -> str:
    if row["status"] == "bounded":
        return "yes"
    if row["status"] == "diverged":
        return f"no: diverged at t = {row['t_diverged']:.2f} s"
    return f"failed: {row['error']}"


def _contacts(row: Mapping) -> str:
    if row["contacts"] is None:
        return "—"
    if not row["contacts"]:
        return "no"
    return f"yes (from t = {row['first_contact']:.2f} s, {row['contact_steps']} steps)"


def format_physics_table(rows: Sequence[Mapping], *, quick: bool = False) -> str:
    """The table as GitHub markdown, with the notes that say how to read it."""
    transient = next((r["transient"] for r in rows if r["transient"] is not None), TRANSIENT)
    head = ["robot", "variant", "what changed", "controller", "bounded", "horizon (s)",
            r"IAE $\int\|e\|dt$", rf"max $\|e\|$, t ≥ {transient:g} s", r"max $\|u\|$ (law)",
            r"max $\|$actuator force$\|$", r"max $\|q\|$ actuated joint", "contacts"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    previous = None
    for r in rows:
        first = (r["robot"], r["variant"]) != previous  # "what changed" once per variant
        previous = (r["robot"], r["variant"])
        cells = [r["robot"], r["variant"], r["changed"] if first else "″", CONTROLLER_NAMES.get(
            r["controller"], r["controller"]), _status(r), fmt(r["horizon"]), fmt(r["iae"]),
            fmt(r["max_error_after_transient"]), fmt(r["max_control"]),
            fmt(r["max_actuator_force"]), fmt(r["max_actuated_travel"]), _contacts(r)]
        lines.append("| " + " | ".join(md_cell(c) for c in cells) + " |")
    notes = [
        "",
        "How to read it:",
        "",
        "* cartpole = Ex. 1 (x_1 = pole angle, rad; u = cart force, N; h = 0.01 s, RK4); "
        "arm = Ex. 3 (x_1 = joint angle, rad; u = armature voltage, V, through the Python DC "
        "motor; actuator force = joint torque, N m; h = 0.001 s, RK4).",
        "* The ideal backstepping controller keeps the NOMINAL analytic model (it is ideal "
        "for the nominal plant; the analytic plants cannot represent friction, damping "
        "changes or contacts), so each variant is an unmodelled change for it. AFBC and IAFC "
        "use no plant model. IAFC exists for Ex. 1 only (second-order plants).",
        "* bounded: the run completed its horizon inside the experiment's state bounds "
        "(Ex. 1: |x_1| <= pi/2, |x_2| <= 100; Ex. 3: |x_i| <= 1000) with a finite control; "
        "IAE and max |u| of a diverged run are those of its partial run up to divergence.",
        "* max |u| is the law's output (before any actuator limit; for voltage_limit, the "
        "clipped voltage). max |actuator force| is MuJoCo's data.actuator_force after each "
        "physics step: the force the cart or the joint really received.",
        "* max |q| actuated joint: the position of the joint the actuator drives, after each "
        "step: for the cart-pole the cart (cart_slide, m), which Ex. 1's laws never "
        "control and which drifts tens of metres in 20 s on the shipped 50 m rail (hence the "
        "end-stop variants); for the arm the shoulder (rad), i.e. x_1. Not part of x and not "
        "bounded.",
        "* contacts: data.ncon > 0 after some physics step (with the first time and the "
        "number of such steps).",
        "* Limits: force_limit uses the cart actuator's forcerange and torque_limit the arm "
        "actuator's ctrlrange (MuJoCo clamps ctrl = motor torque; the motor state x_3 the "
        "law sees is not clamped). voltage_limit clips the law's output (SaturatedLaw), "
        "applied through rollout_mujoco's control_limit.",
        "* Noise: seeded (simulation.seed), added to the measured x_1 the law sees; the "
        "IAE uses the true x_1.",
    ]
    if quick:
        notes += ["", f"QUICK run: {QUICK_HORIZON:g} s horizons and a subset of the "
                  "variants: a smoke test, not the results."]
    return "\n".join(lines + notes) + "\n"


_CSV_FIELDS = ("robot", "experiment", "variant", "changed", "overrides", "controller",
               "status", "bounded", "t_diverged", "horizon", "t_reached", "iae", "iae_sum",
               "max_error_after_transient", "transient", "max_control", "max_actuator_force",
               "actuated_joint", "max_actuated_travel",
               "contacts", "contact_steps", "first_contact", "noise_variance", "seed",
               "voltage_limit", "model_used_by_law", "wall_time", "error", "message")


def _csv(rows: Sequence[Mapping]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=_CSV_FIELDS, extrasaction="ignore",
                            lineterminator="\n")
    writer.writeheader()
    for r in rows:
        writer.writerow({k: ("" if v is None else v) for k, v in r.items()})
    return buf.getvalue()


def plot_physics_table(rows: Sequence[Mapping], *, title: str):
    """Heat map of log10 IAE per variant (rows) and controller (columns), one panel per
    robot; a diverged run is annotated with its divergence time, a failed one greyed."""
    from matplotlib import colormaps
    from matplotlib.colors import Normalize

    from fuzzyctl.plots import new_figure

    robots = [r for r in ROBOTS if any(row["robot"] == r for row in rows)]
    variants = {r: list(dict.fromkeys(row["variant"] for row in rows if row["robot"] == r))
                for r in robots}
    controllers = {r: [c for c in CONTROLLERS if any(
        row["robot"] == r and row["controller"] == c for row in rows)] for r in robots}
    iae = [row["iae"] for row in rows if row["iae"] is not None and row["iae"] > 0]
    low, high = (math.log10(min(iae)), math.log10(max(iae))) if iae else (-2.0, 0.0)
    if high - low < 1e-6:
        low, high = low - 0.5, high + 0.5
    norm, cmap = Normalize(low, high), colormaps["viridis"]
    tallest = max((len(v) for v in variants.values()), default=1)
    fig, axes = new_figure(1, max(len(robots), 1), width=5.6, row_height=0.42 * tallest + 1.2,
                           sharex=False)
    for ax, robot in zip(axes[0], robots, strict=False):
        names, ctrls = variants[robot], controllers[robot]
        grid = np.full((len(names), len(ctrls)), np.nan)
        for row in rows:
            if row["robot"] != robot:
                continue
            i, j = names.index(row["variant"]), ctrls.index(row["controller"])
            if row["iae"] is not None and row["iae"] > 0:
                grid[i, j] = math.log10(row["iae"])
            text = "failed" if row["status"] == "failed" else fmt(row["iae"], 3)
            if row["status"] == "diverged":
                text += f"\n✗ t={row['t_diverged']:.1f}s"
            value = grid[i, j]
            dark = np.isfinite(value) and norm(value) < 0.55
            ax.text(j, i, text, ha="center", va="center", fontsize=7,
                    color="white" if dark else "black",
                    fontweight="bold" if row["status"] != "bounded" else "normal")
        image = ax.imshow(np.ma.masked_invalid(grid), cmap=cmap.with_extremes(bad="0.85"),
                          norm=norm, aspect="auto")
        for i, name in enumerate(names):
            for j, ctrl in enumerate(ctrls):
                row = next((r for r in rows if r["robot"] == robot and r["variant"] == name
                            and r["controller"] == ctrl), None)
                if row is not None and row["status"] != "bounded":
                    ax.add_patch(_cell_frame(ax, j, i))
        ax.set_xticks(range(len(ctrls)), [CONTROLLER_NAMES.get(c, c) for c in ctrls],
                      fontsize=8)
        ax.set_yticks(range(len(names)), names, fontsize=8)
        ax.set_title(f"{robot} ({ROBOTS[robot]})", fontsize=10)
    if robots:
        fig.colorbar(image, ax=list(axes[0]), label=r"log$_{10}$ IAE (rad s)", shrink=0.8)
    fig.suptitle(title, fontsize=11)
    fig.supxlabel("hatched red: diverged (IAE up to the divergence time t); grey: failed run",
                  fontsize=8)
    return fig


def _cell_frame(ax, x: float, y: float):
    from matplotlib.patches import Rectangle

    return Rectangle((x - 0.5, y - 0.5), 1.0, 1.0, fill=False, edgecolor="red",
                     linewidth=1.5, hatch="//", alpha=0.8)


# --------------------------------------------------------------------------- driver


def quick_variants() -> tuple[Variant, ...]:
    return tuple(v for v in VARIANTS if v.quick)


def write_physics_table(
    out_dir: str | Path,
    *,
    quick: bool = False,
    progress: bool = True,
    controllers: Sequence[str] = CONTROLLERS,
    variants: Sequence[Variant] | None = None,
    workers: int = 1,
) -> dict:
    """Run every (variant, controller) pair on MuJoCo and write the table, figure and
    manifest into ``out_dir``.

    Args:
        out_dir: output folder (created; files replaced atomically).
        quick: :data:`QUICK_HORIZON` s horizons and, unless ``variants`` is given, only the
            variants marked ``quick``: a smoke test.
        progress: a progress bar over runs (on a terminal only).
        controllers: which controllers; each runs on the variants whose experiment has it
            (IAFC: Ex. 1 only).
        variants: the variants to run (default :data:`VARIANTS`).
        workers: runs in parallel in this many processes (MuJoCo's control callback is
            process-global, so parallel runs need processes, not threads).

    Returns:
        ``{"rows": [...], "files": [...], "out_dir": ..., "elapsed_s": ...}``.

    Raises:
        ConfigError: an unknown controller or a ``workers`` < 1.
    """
    unknown = [c for c in controllers if c not in CONTROLLERS]
    if unknown:
        raise ConfigError(f"unknown controller {unknown[0]!r}; available: "
                          f"{', '.join(CONTROLLERS)}")
    if workers < 1:
        raise ConfigError(f"workers must be >= 1, got {workers}")
    start = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if variants is None:
        variants = quick_variants() if quick else VARIANTS
    horizon = QUICK_HORIZON if quick else None
    available = {name: load_experiment(name).available_controllers()
                 for name in {v.experiment for v in variants}}
    jobs = [(v, c, horizon) for v in variants for c in controllers
            if c in available[v.experiment]]

    bar = progress_bar(total=len(jobs), desc="physics table", enabled=progress, unit="run")
    rows: list[dict] = []
    try:
        if workers == 1:
            for job in jobs:
                bar.set_postfix_str(f"{job[0].robot}/{job[0].name}/{job[1]}")
                rows.append(_run_job(job))
                bar.update(1)
        else:
            context = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
                futures = [pool.submit(_run_job, job) for job in jobs]
                for job, future in zip(jobs, futures, strict=True):
                    try:
                        rows.append(future.result())
                    except Exception as exc:  # the worker process itself died
                        rows.append(_lost_row(job, exc))
                    bar.update(1)
    finally:
        bar.close()

    title = "Controllers on MuJoCo physics variants: IAE"
    if quick:
        title += f" (QUICK: {QUICK_HORIZON:g} s)"
    files = [
        write_text(out / "physics_table.md", "# Physics variants: AFBC, IAFC and ideal "
                   "backstepping on MuJoCo\n\n" + format_physics_table(rows, quick=quick)),
        write_text(out / "physics_table.csv", _csv(rows)),
        write_json(out / "physics_table.json", {"quick": quick, "rows": rows}),
    ]
    from fuzzyctl.plots import save_figure

    files.append(save_figure(plot_physics_table(rows, title=title), out / "physics_table.png"))
    elapsed = time.perf_counter() - start
    manifest = {
        "metadata": run_metadata(),
        "quick": quick,
        "elapsed_s": round(elapsed, 3),
        "workers": workers,
        "controllers": list(controllers),
        "horizon_override": horizon,
        "transient": TRANSIENT,
        "variants": [{
            "robot": v.robot, "name": v.name, "experiment": v.experiment,
            "changed": v.changed, "overrides": v.overrides.to_data(),
            "settings": list(v.settings), "voltage_limit": v.voltage_limit,
            "config": _config_data(v, horizon),
        } for v in variants],
        "runs": [{k: r[k] for k in ("robot", "variant", "controller", "status", "seed",
                                    "noise_variance", "horizon", "wall_time")}
                 for r in rows],
        "files": sorted(p.name for p in files) + ["manifest.json"],
    }
    files.append(write_json(out / "manifest.json", manifest))
    return {"out_dir": str(out), "rows": rows, "files": sorted(p.name for p in files),
            "elapsed_s": elapsed}


def _lost_row(job: tuple[Variant, str, float | None], exc: BaseException) -> dict:
    row = _base_row(*job)
    row["error"] = row["message"] = f"worker lost: {type(exc).__name__}: {exc}"
    return row


def _config_data(variant: Variant, horizon: float | None) -> dict | str:
    try:
        return to_data(variant.config(horizon=horizon))
    except Exception as exc:  # a broken variant still gets its manifest entry
        return f"{type(exc).__name__}: {exc}"
