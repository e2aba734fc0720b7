"""Tuning a plant spec's AFBC design: an Optuna search over a robustness set (issue 19).

``fuzzyctl tune SPEC --out DIR`` (:func:`tune`) searches a few interpretable design keys
of every joint (:data:`SEARCH`: k of step 1, and k, lambda, Gamma_n1, Gamma_n2 of the last
step), each on a log scale around the value the spec derives (or gives). A trial runs the
design on the :class:`RobustnessSet` (the nominal robot, its payload -30 % and +30 %,
output noise, a push) and is *feasible* only if every run's verdict is a success
(``metrics["success"]``); its value is the mean over the runs of the IAE summed over the
joints (:func:`fuzzyctl.analysis.metrics.totals`). The design is derived once, on the nominal robot,
as a sweep does: the variants change the robot, not the design.

Infeasible trials are recorded as Optuna constraints (``failed_runs`` > 0, one per failed
run), not as a large value: TPE then ranks them by how many runs failed and keeps them out
of its model of good designs, the IAE of the runs is kept for the report, and
``study.best_trial`` is the best feasible one. The study lives in ``DIR/study.journal``
(Optuna's journal file): a rerun with the same ``--out`` adds its ``--trials`` to those
already done. The files it writes: :mod:`fuzzyctl.studies.tuning_report`.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import math
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fuzzyctl.errors import ConfigError, FuzzyctlError

#: The keys searched, per joint: (step, key, factor, why). Each is searched log-uniformly
#: on [derived / factor, derived * factor]: every one is a positive scale whose effect is
#: multiplicative, and the derived value (the robot's own design) is the centre.
SEARCH: tuple[tuple[str, str, float, str], ...] = (
    ("first", "k", 4.0, "alpha_1's gain (1/s): how hard the output is pulled onto y_m; 4x "
     "either way spans a loop that lags the reference to one near the sampled-loop limit"),
    ("last", "k", 4.0, "the last step's gain on z_n: the stiffness of u; the loop gain of one "
     "control period grows with it (fuzzyctl check), so 4x up reaches chattering"),
    ("last", "lam", 10.0, "the tanh width lambda (robust term): small makes it a switch "
     "(chattering), large a soft gain that lets the unknown term through; a decade each way"),
    ("last", "rate_psi", 10.0, "Gamma_n1, psi's adaptation rate: too fast turns noise into "
     "gain (README: Ex. 3 with its noise), too slow never adapts within the run"),
    ("last", "rate_theta", 10.0, "Gamma_n2, thetahat's adaptation rate: as rate_psi, for the "
     "robust term's bound"),
)
#: --trials when not given, and with --quick.
TRIALS, QUICK_TRIALS = 40, 8
#: --quick: each run this share of the spec's horizon.
QUICK_HORIZON = 0.5
STUDY_FILE = "study.journal"


@dataclass(frozen=True)
class RobustnessSet:
    """The runs of every trial; a trial is feasible only if each one succeeds.

    Attributes:
        payload: the payload body's mass and inertia times 1 - payload and 1 + payload
            (0.3: the +-30 % the README's physics variants and baselines use).
        payload_body: the body scaled (and pushed); None: :func:`payload_body`.
        noise_std: the output noise's standard deviation (rad or m): 1e-3, an encoder-grade
            measurement (Ex. 3's printed 0.0316 breaks most real arms: README).
        noise_period: a new noise draw every this long (s; rounded to whole physics steps):
            the paper's 0.01 s sample.
        push_speed: the push changes the joints' velocity by at most this (rad/s or m/s),
            the order of the shipped waypoint trajectories' peak joint speeds (0.45-1.1
            rad/s) (:func:`push_disturbance`).
        push_at: the push's time as a share of the horizon (the motion goes on after it,
            so the verdict judges the recovery).
        quick: nominal, +payload and the push only (``--quick``).
    """

    payload: float = 0.3
    payload_body: str | None = None
    noise_std: float = 1e-3
    noise_period: float = 0.01
    push_speed: float = 1.0
    push_at: float = 0.5
    quick: bool = False

    def names(self) -> tuple[str, ...]:
        """The runs' names, in the order they run."""
        heavy, light = f"payload +{self.payload:.0%}", f"payload -{self.payload:.0%}"
        if self.quick:
            return ("nominal", heavy, "push")
        return ("nominal", light, heavy, "noise", "push")


@dataclass(frozen=True)
class Param:
    """One searched design key: ``key`` (``--set`` syntax) of joint ``joint``."""

    key: str
    joint: str
    step: int
    name: str
    derived: float
    low: float
    high: float

    def to_data(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass
class TuneResult:
    """What :func:`tune` did: the study's trials (``trials``, as :func:`trial_record`),
    the best feasible one (None if none), the files written and how many trials were there
    before this call."""

    out: Path
    trials: list[dict[str, Any]]
    best: dict[str, Any] | None
    previous: int
    files: list[str]
    spec_path: Path | None


def _optuna():
    """Optuna, or a clear error naming the extra."""
    try:
        import optuna
    except ImportError:
        raise ConfigError('fuzzyctl tune needs Optuna: pip install "fuzzyctl[tune]"') from None
    return optuna


# ------------------------------------------------------------------ the design's keys


def _joint_tables(data: Mapping[str, Any]) -> list[tuple[str, str, Mapping]]:
    """(key prefix, joint name, designed [afbc] table) of every joint of designed data."""
    mj = data["mujoco"]
    if "joints" in mj:
        return [(f"mujoco.joints.{i}.afbc", j["name"], j["afbc"])
                for i, j in enumerate(mj["joints"])]
    return [("afbc", mj.get("joint", ""), data["afbc"])]


def search_space(designed: Mapping[str, Any]) -> list[Param]:
    """The searched keys of designed data (:data:`SEARCH`), each centred on its value there.

    Raises:
        ConfigError: a joint's design has no step to tune.
    """
    from fuzzyctl.laws.afbc import StepDesign

    defaults = {f.name: f.default for f in dataclasses.fields(StepDesign)}
    space: list[Param] = []
    for prefix, joint, afbc in _joint_tables(designed):
        steps = afbc.get("steps") or []
        if not steps:
            raise ConfigError(f"joint {joint!r}: its [afbc] has no steps to tune")
        seen = set()
        for which, name, factor, _why in SEARCH:
            step = 0 if which == "first" else len(steps) - 1
            if (step, name) in seen or (name != "k" and steps[step].get("fuzzy") is False):
                continue  # one step only; a known-model step has only k
            seen.add((step, name))
            value = float(steps[step].get(name, defaults[name]))
            space.append(Param(f"{prefix}.steps.{step}.{name}", joint, step, name, value,
                               value / factor, value * factor))
    return space


def with_design(raw: Mapping[str, Any], designed: Mapping[str, Any],
                values: Mapping[str, float]) -> dict[str, Any]:
    """The spec's data as written (``raw``) with the tuned ``values`` (key -> value) set
    as [afbc] keys; the rest of each design is still derived. ``joints = "actuated"`` is
    written out as the list it expands to (``designed``'s joints, without their [afbc]),
    so that each joint can carry its own keys."""
    out = copy.deepcopy(dict(raw))
    mj = out.get("mujoco") or {}
    if mj.get("joints") == "actuated":
        mj.pop("every_joint", None)
        mj["joints"] = [{k: v for k, v in j.items() if k != "afbc"}
                        for j in copy.deepcopy(designed["mujoco"]["joints"])]
    for key, value in values.items():
        parts = key.split(".")
        node: Any = out
        for part in parts[:-3]:  # down to the joint's (or the spec's) [afbc]
            node = node[int(part)] if isinstance(node, list) else node.setdefault(part, {})
        steps = node.setdefault("steps", {})
        step = int(parts[-2])
        if isinstance(steps, list):
            steps[step][parts[-1]] = float(value)
        else:
            steps.setdefault(str(step), {})[parts[-1]] = float(value)
    return out


# ------------------------------------------------------------------ the robustness set


def payload_body(model, joint_ids: Sequence[int]) -> str:
    """The body a payload sits on: of the bodies the controlled joints move (the subtree of
    the first joint's body), the last one with at least 1 % of that subtree's mass (the
    JACO's b_6 is a 1e-9 kg ring: b_5).

    Raises:
        ModelError: no named body qualifies (give ``--payload-body``).
    """
    import mujoco

    from fuzzyctl.errors import ModelError

    root = min(int(model.jnt_bodyid[j]) for j in joint_ids)
    floor = 0.01 * float(model.body_subtreemass[root])
    for body in range(model.nbody - 1, root - 1, -1):
        b, inside = body, False
        while b > 0 and not inside:
            inside, b = b == root, int(model.body_parentid[b])
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, body)
        if inside and name and float(model.body_mass[body]) >= floor:
            return name
    raise ModelError("no named body with mass is moved by the controlled joints; name the "
                     "payload body (--payload-body NAME)")


def push_disturbance(config, body: str, speed: float, at: float) -> dict[str, Any] | None:
    """A one-step push on ``body``'s centre of mass at time ``at`` (s), sized so that the
    largest change it makes in a controlled joint's velocity is ``speed``, along the world
    axis that moves the joints most; computed at the reference's pose at ``at``, at rest.
    None if no axis moves them (a body the joints do not carry)."""
    import mujoco

    from fuzzyctl.config.model_cache import cached_model, mujoco_plant

    model = cached_model(config)
    plant = mujoco_plant(config, model)
    plants = plant.plants if config.multi else (plant,)
    x = np.array(config.x0, dtype=float)
    starts = np.cumsum([0, *(p.order for p in plants)])[:-1]
    for s, ref in zip(starts, config.references, strict=True):
        x[s], x[s + 1] = float(np.ravel(ref(np.array([at])))[0]), 0.0
    data = mujoco.MjData(model)
    plant.set_state(data, x)
    bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)
    jacp, full = np.zeros((3, model.nv)), np.zeros((model.nv, model.nv))
    mujoco.mj_jacBodyCom(model, data, jacp, None, bid)
    mujoco.mj_fullM(model, data, full)
    dofs = [p.indices[1] for p in plants]
    kick = np.linalg.solve(full, jacp.T)[dofs]  # joint velocity change per N s, per axis
    axis = int(np.argmax(np.max(np.abs(kick), axis=0)))
    per_impulse = float(np.max(np.abs(kick[:, axis])))
    if per_impulse < 1e-12:
        return None
    direction = [0.0, 0.0, 0.0]
    direction[axis] = 1.0
    return {"kind": "impulse", "entry": "dynamics", "body": body, "direction": direction,
            "impulse": speed / per_impulse, "start": at}


def variant_data(designed: Mapping[str, Any], name: str, robustness: RobustnessSet, *,
                 body: str, push: Mapping[str, Any] | None, step: float,
                 horizon: float) -> dict[str, Any]:
    """Designed data changed for robustness run ``name`` (:meth:`RobustnessSet.names`),
    run for ``horizon`` s."""
    data = copy.deepcopy(dict(designed))
    sim = data.setdefault("simulation", {})
    sim["duration"] = float(horizon)
    if name.startswith("payload"):
        scale = 1 + robustness.payload if "+" in name else 1 - robustness.payload
        bodies = data["mujoco"].setdefault("overrides", {}).setdefault("bodies", [])
        entry = next((b for b in bodies if b.get("name") == body), None)
        if entry is None:
            bodies.append({"name": body, "mass_scale": scale})
        elif "mass" in entry:
            entry["mass"] = float(entry["mass"]) * scale
        else:
            entry["mass_scale"] = float(entry.get("mass_scale", 1.0)) * scale
    elif name == "noise":
        period = step * max(1, round(robustness.noise_period / step))
        sim.setdefault("disturbances", []).append(
            {"kind": "held", "entry": "output", "state": 0, "distribution": "gaussian",
             "std": robustness.noise_std, "period": period})
    elif name == "push" and push is not None:
        sim.setdefault("disturbances", []).append(dict(push))
    return data


def run_variant(data: Mapping[str, Any]) -> dict[str, Any]:
    """One run of designed data on MuJoCo: its verdict and IAE (a refusal is a failed run)."""
    from fuzzyctl.analysis.metrics import compute_metrics, totals
    from fuzzyctl.config.experiment import ExperimentConfig
    from fuzzyctl.config.spec import check_run
    from fuzzyctl.core.data import from_data
    from fuzzyctl.runner import rollout

    try:
        config = from_data(ExperimentConfig, data)
        law = config.build_controller()
        check_run(config, "mujoco", law)
        traj = rollout(config, backend="mujoco", controller=law)
    except FuzzyctlError as exc:
        return {"success": False, "summary": f"refused: {exc}", "iae": None}
    metrics = compute_metrics(traj)
    iae = totals(metrics)["iae"]
    return {"success": bool(metrics["success"]), "summary": metrics["summary"],
            "iae": float(iae) if iae is not None and math.isfinite(iae) else None,
            "saturation": metrics.get("saturation_fraction"),
            "chattering_hz": metrics.get("chattering_hz"), "message": traj.message}


# ------------------------------------------------------------------ the study


@dataclass
class _Setup:
    """Everything one study depends on, fixed when it starts (its fingerprint)."""

    name: str
    spec: str
    raw: dict[str, Any]
    designed: dict[str, Any]
    space: list[Param]
    robustness: RobustnessSet
    body: str
    push: dict[str, Any] | None
    step: float
    horizon: float

    def fingerprint(self) -> dict[str, Any]:
        return json.loads(json.dumps({
            "spec": self.raw, "space": [p.to_data() for p in self.space],
            "robustness": dataclasses.asdict(self.robustness), "payload_body": self.body,
            "push": self.push, "horizon": self.horizon}, default=str))


def prepare(spec: str | Path, *, overrides: Sequence[str] = (), quick: bool = False,
            robustness: RobustnessSet | None = None) -> _Setup:
    """Read and design ``spec`` (``--set`` overrides first), check that it runs, and fix
    the search space and the robustness set.

    Raises:
        ConfigError, ModelError: a bad spec (unknown name, no [mujoco] table, a refusal).
    """
    from fuzzyctl.config.experiment import ExperimentConfig, read_experiment_data
    from fuzzyctl.config.model_cache import cached_model, mujoco_plant
    from fuzzyctl.config.spec import check_run, design
    from fuzzyctl.config.toml import apply_overrides
    from fuzzyctl.core.data import from_data

    robustness = dataclasses.replace(robustness or RobustnessSet(), quick=quick)
    raw = apply_overrides(read_experiment_data(spec), tuple(overrides))
    if not isinstance(raw.get("mujoco"), Mapping):
        raise ConfigError(f"{spec}: fuzzyctl tune needs a MuJoCo plant spec (a [mujoco] "
                          "table); see experiments/robots/")
    designed = design(raw)
    config = from_data(ExperimentConfig, designed)
    check_run(config, "mujoco")
    plant = mujoco_plant(config)
    ids = [p.joint_id for p in plant.plants] if config.multi else [plant.joint_id]
    body = robustness.payload_body or payload_body(cached_model(config), ids)
    horizon = config.simulation.duration * (QUICK_HORIZON if quick else 1.0)
    push = push_disturbance(config, body, robustness.push_speed, robustness.push_at * horizon)
    return _Setup(config.name, str(spec), raw, designed, search_space(designed), robustness,
                  body, push, plant.timestep, horizon)


def evaluate(setup: _Setup, values: Mapping[str, float]) -> dict[str, Any]:
    """A design (key -> value) on every run of the robustness set: the runs, whether all
    succeeded, and the mean IAE (None if a run has none)."""
    from fuzzyctl.config.spec import design

    designed = design(with_design(setup.raw, setup.designed, values))
    runs = {}
    for name in setup.robustness.names():
        runs[name] = run_variant(variant_data(designed, name, setup.robustness,
                                              body=setup.body, push=setup.push,
                                              step=setup.step, horizon=setup.horizon))
    iaes = [r["iae"] for r in runs.values()]
    mean = None if any(v is None for v in iaes) else float(np.mean(iaes))
    return {"runs": runs, "feasible": all(r["success"] for r in runs.values()),
            "failed_runs": sum(not r["success"] for r in runs.values()), "iae": mean}


#: The value of a trial without an IAE (a refused or non-finite run): never the best.
NO_IAE = 1e12


def _open_study(out: Path, setup: _Setup, seed: int):
    """The study in ``out`` (created, or loaded and checked against ``setup``)."""
    optuna = _optuna()
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    storage = JournalStorage(JournalFileBackend(str(out / STUDY_FILE)))
    names = [s.study_name for s in storage.get_all_studies()]
    fingerprint = setup.fingerprint()
    if "tune" in names:
        previous = optuna.load_study(study_name="tune", storage=storage)
        stored = previous.user_attrs.get("setup")
        if stored != fingerprint:
            changed = sorted(k for k in fingerprint if (stored or {}).get(k) != fingerprint[k])
            raise ConfigError(
                f"{out} holds a study of another setup ({', '.join(changed) or 'unknown'} "
                "differ: the spec, its derived design, --quick or the robustness set); "
                "give a new --out, or the options it was started with")
        done = len(previous.trials)
    else:
        done = 0
    sampler = optuna.samplers.TPESampler(seed=seed + done)  # a resumed study draws anew
    study = optuna.create_study(study_name="tune", storage=storage, sampler=sampler,
                                direction="minimize", load_if_exists=True)
    if done == 0:
        study.set_user_attr("setup", fingerprint)
        study.set_user_attr("seed", seed)
        study.enqueue_trial({p.key: p.derived for p in setup.space})  # the derived design
    return study


def trial_record(trial) -> dict[str, Any]:
    """One finished trial as plain data (what ``trials.json`` lists)."""
    attrs = trial.user_attrs
    return {"number": trial.number, "state": trial.state.name, "params": dict(trial.params),
            "iae": attrs.get("iae"), "feasible": attrs.get("feasible", False),
            "failed_runs": attrs.get("failed_runs"), "runs": attrs.get("runs", {}),
            "derived": trial.number == 0}


def tune(spec: str | Path, *, out: str | Path, trials: int | None = None, seed: int = 0,
         quick: bool = False, overrides: Sequence[str] = (),
         robustness: RobustnessSet | None = None, progress: bool = False,
         argv: Sequence[str] | None = None) -> TuneResult:
    """Search ``spec``'s design (module docstring) for ``trials`` more trials (default
    :data:`TRIALS`, :data:`QUICK_TRIALS` with ``quick``) and write the results to ``out``
    (:func:`fuzzyctl.studies.tuning_report.write_results`). ``seed``: the TPE sampler's (plus the
    trials already done, when resumed); the runs' noise is the spec's own seed.

    Raises:
        ConfigError: a bad spec or option, Optuna missing, or ``out`` holding another study.
        ResultsError: ``out`` cannot be written.
    """
    from fuzzyctl.core.io import writable_dir
    from fuzzyctl.core.progress import progress_bar
    from fuzzyctl.studies.tuning_report import write_results

    count = trials if trials is not None else (QUICK_TRIALS if quick else TRIALS)
    if count < 0:
        raise ConfigError(f"--trials must be >= 0, got {count}")
    optuna = _optuna()
    setup = prepare(spec, overrides=overrides, quick=quick, robustness=robustness)
    out = writable_dir(out)
    started = time.perf_counter()
    verbosity = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        study = _open_study(out, setup, seed)
        previous = sum(t.state.name == "COMPLETE" for t in study.trials)
        bar = progress_bar(total=count, desc=f"tune {setup.name}", unit="trial",
                           enabled=progress, keep=True)

        def objective(trial) -> float:
            values = {p.key: trial.suggest_float(p.key, p.low, p.high, log=True)
                      for p in setup.space}
            result = evaluate(setup, values)
            for key in ("iae", "feasible", "failed_runs", "runs"):
                trial.set_user_attr(key, result[key])
            trial.set_constraint("failed_runs", float(result["failed_runs"]))
            return result["iae"] if result["iae"] is not None else NO_IAE

        def tick(study, trial) -> None:
            bar.update(1)
            best = _best(study)
            bar.set_postfix_str("no feasible trial yet" if best is None else
                                f"best IAE {best['iae']:.4g} (trial {best['number']})")

        with bar:
            study.optimize(objective, n_trials=count, callbacks=[tick], catch=())
    finally:
        optuna.logging.set_verbosity(verbosity)
    records = [trial_record(t) for t in study.trials if t.state.name == "COMPLETE"]
    best = _best(study)
    files, spec_path = write_results(out, setup, records, best, seed=seed, count=count,
                                     previous=previous, argv=argv,
                                     wall_time=time.perf_counter() - started)
    return TuneResult(out, records, best, previous, files, spec_path)


def _best(study) -> dict[str, Any] | None:
    """The best feasible finished trial's record, or None."""
    feasible = [t for t in study.trials if t.state.name == "COMPLETE"
                and t.user_attrs.get("feasible") and t.value is not None]
    if not feasible:
        return None
    return trial_record(min(feasible, key=lambda t: (t.value, t.number)))


# ------------------------------------------------------------------ the command line

TUNE_EPILOG = """examples:
  fuzzyctl tune robots/two_link_arm --out results/tune/two_link_arm
  fuzzyctl tune robots/two_link_arm --out results/tune/two_link_arm --trials 20  # 20 more
  fuzzyctl tune my_arm.toml --out tune_my_arm --quick --set simulation.duration=6
  fuzzyctl run results/tune/two_link_arm/two_link_arm_tuned.toml --backend mujoco
"""


def add_tune_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add the ``tune`` subcommand to the fuzzyctl CLI's subparsers."""
    p = subparsers.add_parser(
        "tune", help="search a plant spec's AFBC design over a robustness set (Optuna)",
        description="Search a MuJoCo plant spec's AFBC design with Optuna (TPE, seeded):\n"
        "per joint, k of step 1 and k, lambda, rate_psi, rate_theta of the last step, on a\n"
        "log scale around the derived values. Each trial runs the nominal robot, its\n"
        "payload -30 % and +30 %, output noise and a push; it is feasible only if every\n"
        "run's verdict is a success, and its value is the mean IAE (summed over joints).\n"
        "Writes OUT/<name>_tuned.toml (a spec `fuzzyctl run` takes), trials.json,\n"
        "best.md, trials.png, config.json and manifest.json; OUT/study.journal keeps the\n"
        "study, so running again with the same --out adds trials. Needs the tune extra:\n"
        'pip install "fuzzyctl[tune]".',
        epilog=TUNE_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("experiment", metavar="SPEC",
                   help="plant spec name (e.g. robots/two_link_arm) or TOML path")
    p.add_argument("--out", required=True, type=Path, metavar="DIR",
                   help="output folder (reuse it to resume the study)")
    p.add_argument("--trials", type=int, default=None, metavar="N",
                   help=f"trials to run now, added to those already in DIR (default "
                   f"{TRIALS}; {QUICK_TRIALS} with --quick)")
    p.add_argument("--seed", type=int, default=0,
                   help="the sampler's seed (default 0); the runs' noise keeps the spec's "
                   "simulation.seed")
    p.add_argument("--quick", action="store_true",
                   help=f"fewer, shorter runs: nominal, +payload and the push, each "
                   f"{QUICK_HORIZON:g} times the spec's horizon")
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="KEY=VALUE", help="override a spec value before tuning, as for "
                   "`run` (e.g. simulation.duration=6)")
    p.add_argument("--payload-body", default=None, metavar="NAME",
                   help="the body whose mass is scaled and which is pushed (default: the "
                   "last link with mass that the controlled joints move)")
    p.set_defaults(func=cmd_tune)
    return p


def cmd_tune(args: argparse.Namespace) -> int:
    """``fuzzyctl tune``: run the trials, then print the best and where the files are;
    exit 1 when no trial is feasible."""
    robustness = RobustnessSet(payload_body=args.payload_body)
    _optuna()
    if not args.quiet:
        print(f"tune {args.experiment} -> {args.out}", flush=True)
    result = tune(args.experiment, out=args.out, trials=args.trials, seed=args.seed,
                  quick=args.quick, overrides=tuple(args.overrides), robustness=robustness,
                  progress=True, argv=sys.argv)
    done = len(result.trials)
    feasible = sum(t["feasible"] for t in result.trials)
    print(f"  {result.previous} trials were already done, {done - result.previous} ran now: "
          f"{done} in all, {feasible} feasible")
    derived = next((t for t in result.trials if t["derived"]), None)
    if derived is not None and not args.quiet:
        print("  derived design: " + (f"IAE {derived['iae']:.4g}" if derived["feasible"]
                                      else "infeasible: " + _first_failure(derived)))
    if result.best is None:
        print("  no feasible trial: every design failed a run (trials.json says which); "
              "no tuned spec written")
        print(f"  report: {result.out / 'best.md'}")
        return 1
    best = result.best
    print(f"  best: trial {best['number']}, mean IAE {best['iae']:.4g} over "
          f"{len(best['runs'])} runs, all succeeded")
    print(f"  tuned spec: {result.spec_path}")
    print(f"  report: {result.out / 'best.md'}, {result.out / 'trials.png'}")
    return 0


def _first_failure(record: Mapping[str, Any]) -> str:
    for name, run in record["runs"].items():
        if not run["success"]:
            return f"{name}: {run['summary']}"
    return "?"
