"""Compile numba's kernels on every core before a long job.

numba compiles each closed loop the first time it runs (minutes in all on a fresh
checkout) on one core, and caches it on disk (:mod:`fuzzyctl.core.cache`). A job that
needs many kernels (``fuzzyctl reproduce``, the test suite) calls :func:`warm_cache`
first: tiny rollouts of every controller on every backend and engine, grouped so that the
groups sharing the most code run in one process, spread over ``workers`` spawned
processes. The job then loads what they compiled from the cache. A marker per unit, in a
folder named after the sources' stamp, records a finished unit, so a warm cache costs no
process at all.

Warming is an optimisation only: a unit that fails is reported and skipped (the job itself
meets the same error with its own message), and a kernel the units missed is compiled by
the job as before.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path

#: The experiments whose laws differ in kind (AFBC on floats or on jets, IAFC, ideal
#: backstepping: one compiled entry each) or that run other pieces (the motor, several
#: joints, a Python law's per-step kernels); the loops themselves are compiled once.
EXPERIMENTS = ("ex1_pendulum", "ex2_tracking", "ex3_arm_tracking", "robots/dmc_cartpole",
               "robots/geared_arm", "robots/two_link_arm", "robots/dmc_reacher",
               "robots/jaco_arm")
#: A Python law on a multi-joint spec (the baselines of :mod:`fuzzyctl.studies.baselines`,
#: which ``reproduce`` runs too): the callback engine's per-step kernels for several joints.
BASELINE = "fuzzyctl.studies.baselines:pd"
#: Settings compiled apart from the default (``make test`` warms them, ``reproduce`` runs
#: none): ``simulation.law_at = "stages"`` (the law at
#: RK4's stages, one joint, through an entry compiled into the loop), on the cart-pole and
#: on Ex. 3's arm with its motor; AFBC on MuJoCo's engines only.
VARIANTS = (("ex1_pendulum", ("simulation.law_at=stages",)),
            ("ex3_arm_tracking", ("simulation.law_at=stages",)))
#: What is warmed by default (what ``reproduce`` runs): simulators, each the analytic backend
#: ("analytic") or one of MuJoCo's engines (:data:`fuzzyctl.sim.mujoco.ENGINES`).
SIMULATORS = ("analytic", "compiled")
#: Simulated seconds of a warm-up rollout: a few steps compile the whole loop.
WARM_DURATION = 0.02


@dataclass(frozen=True, order=True)
class Unit:
    """One tiny rollout: ``controller`` on ``experiment`` with ``engine`` ("analytic", or
    the MuJoCo engine "compiled" / "callback"), with ``overrides`` (``--set`` syntax)."""

    experiment: str
    controller: str
    engine: str
    overrides: tuple[str, ...] = ()

    @property
    def name(self) -> str:
        """The unit in words (its marker's name too)."""
        extra = "".join(f"-{o.replace('=', '_')}" for o in self.overrides)
        return (f"{self.experiment.replace('/', '_')}-{self.controller}-{self.engine}"
                f"{extra}")


def units(experiments: Iterable[str] = EXPERIMENTS,
          engines: Sequence[str] = SIMULATORS,
          variants: Iterable[tuple[str, tuple[str, ...]]] = ()) -> list[Unit]:
    """Every (experiment, available controller, engine) that the experiment can run; for
    a multi-joint spec also :data:`BASELINE` on the callback engine; then AFBC on each
    MuJoCo engine in ``engines`` for each of ``variants`` (e.g. :data:`VARIANTS`)."""
    from fuzzyctl.config.spec import load_experiment

    out = []
    for name in experiments:
        config = load_experiment(name)
        for controller in config.available_controllers():
            for engine in engines:
                if engine == "analytic" and config.plant is None:
                    continue
                if engine != "analytic" and config.mujoco is None:
                    continue
                out.append(Unit(name, controller, engine))
        if config.multi and engines != ("analytic",):
            out.append(Unit(name, BASELINE, "callback"))
    out += [Unit(name, "afbc", engine, tuple(overrides)) for name, overrides in variants
            for engine in engines if engine != "analytic"]
    return out


def groups(todo: Sequence[Unit]) -> list[list[Unit]]:
    """The units in two groups, one per side: the analytic simulator's and MuJoCo's.
    Every loop is compiled once for all laws and each law once for all loops
    (:mod:`fuzzyctl.laws.abi`), so what two processes would compile twice is what both
    sides need at the same time. The analytic side starts with ideal backstepping (its
    entry, on jets, takes the longest), MuJoCo's with AFBC (the loops of both engines)."""
    analytic = sorted((u for u in todo if u.engine == "analytic"),
                      key=lambda u: u.controller != "ideal")
    mujoco = sorted((u for u in todo if u.engine != "analytic"),
                    key=lambda u: (u.controller != "afbc", u.engine != "compiled"))
    return [g for g in (analytic, mujoco) if g]


def run_unit(unit: Unit) -> float:
    """Run one unit; its wall time (s)."""
    from fuzzyctl.config.spec import load_experiment
    from fuzzyctl.runner import rollout

    started = time.perf_counter()
    config = load_experiment(unit.experiment, (f"simulation.duration={WARM_DURATION}",
                                               *unit.overrides))
    if unit.engine == "analytic":
        rollout(config, backend="analytic", controller=unit.controller)
    else:
        rollout(config, backend="mujoco", controller=unit.controller, engine=unit.engine)
    return time.perf_counter() - started


def run_group(group: Sequence[Unit]) -> list[tuple[Unit, float | str]]:
    """Run the units of a group in order; each unit's seconds, or its error as text."""
    from fuzzyctl.outputs.gl import ensure_gl_backend

    ensure_gl_backend()
    out: list[tuple[Unit, float | str]] = []
    for unit in group:
        try:
            out.append((unit, run_unit(unit)))
        except Exception as error:  # noqa: BLE001  (reported; the job meets it itself)
            out.append((unit, f"{type(error).__name__}: {error}"))
    return out


def marker_path(unit: Unit) -> Path:
    """The file that records a finished warm-up of ``unit`` on these sources (beside
    numba's cache)."""
    from fuzzyctl.core.cache import PACKAGE, sources_stamp

    folder = os.environ.get("NUMBA_CACHE_DIR")
    base = Path(folder) if folder else PACKAGE / "core" / "__pycache__"
    return base / f"fuzzyctl-warm-{sources_stamp()[:16]}" / unit.name


def warm_cache(todo: Sequence[Unit] | None = None, *, workers: int | None = None,
               force: bool = False, log: Callable[[str], None] | None = None
               ) -> list[tuple[Unit, float | str]]:
    """Compile the kernels of ``todo`` (default :func:`units`) on ``workers`` processes
    (default: the cores), skipping the units already warmed on these sources (``force``
    runs them again). Returns what each unit run took or the error it raised."""
    todo = [u for u in (units() if todo is None else todo)
            if force or not marker_path(u).exists()]
    if not todo:
        return []
    workers = max(1, min(workers or os.cpu_count() or 1, len(todo)))
    started = time.perf_counter()
    if log:
        log(f"compiling the kernels on {workers} process{'es' if workers > 1 else ''} "
            f"({len(todo)} tiny rollouts; once per checkout, then numba's cache serves them)")
    done: list[tuple[Unit, float | str]] = []
    if workers == 1:
        done = run_group(todo)
    else:
        with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
            for result in pool.map(run_group, groups(todo)):
                done.extend(result)
    failed = [(u, r) for u, r in done if isinstance(r, str)]
    if log:
        log(f"kernels compiled in {time.perf_counter() - started:.0f} s"
            + (f"; {len(failed)} unit(s) failed: " + "; ".join(
                f"{u.name}: {r}" for u, r in failed) if failed else ""))
        log("  seconds per unit: " + ", ".join(
            f"{u.name} {r:.0f}" for u, r in sorted(
                (d for d in done if not isinstance(d[1], str)), key=lambda d: -d[1])))
    for unit, result in done:
        if not isinstance(result, str):
            try:
                marker_path(unit).parent.mkdir(parents=True, exist_ok=True)
                marker_path(unit).touch()
            except OSError:  # a read-only install: warming again next time is harmless
                pass
    return done


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m fuzzyctl.studies.warmup [--engines analytic,compiled,callback] [--workers N]
    [--force]``: what ``make test`` runs before the tests (:data:`VARIANTS` included)."""
    import argparse
    import sys

    parser = argparse.ArgumentParser(prog="python -m fuzzyctl.studies.warmup",
                                     description=main.__doc__)
    parser.add_argument("--engines", default=",".join(SIMULATORS),
                        help="comma-separated: analytic, compiled, callback (default: %(default)s)")
    parser.add_argument("--workers", type=int, default=None, help="processes (default: cores)")
    parser.add_argument("--force", action="store_true", help="warm even if marked warm")
    args = parser.parse_args(argv)
    engines = tuple(e for e in args.engines.split(",") if e)
    warm_cache(units(engines=engines, variants=VARIANTS), workers=args.workers,
               force=args.force,
               log=lambda line: print(line, file=sys.stderr, flush=True))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
