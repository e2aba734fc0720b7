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

#: The experiments whose kernels differ in type (the others share these specialisations).
EXPERIMENTS = ("ex1_pendulum", "ex2_tracking", "ex3_arm_tracking", "robots/dmc_cartpole",
               "robots/geared_arm")
#: Backends and engines warmed by default: what ``reproduce`` runs.
ENGINES = ("analytic", "compiled")
#: Simulated seconds of a warm-up rollout: a few steps compile the whole loop.
WARM_DURATION = 0.02


@dataclass(frozen=True, order=True)
class Unit:
    """One tiny rollout: ``controller`` on ``experiment`` with ``engine`` ("analytic", or
    the MuJoCo engine "compiled" / "callback")."""

    experiment: str
    controller: str
    engine: str


def units(experiments: Iterable[str] = EXPERIMENTS,
          engines: Sequence[str] = ENGINES) -> list[Unit]:
    """Every (experiment, available controller, engine) that the experiment can run."""
    from fuzzyctl.spec import load_experiment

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
    return out


def groups(todo: Sequence[Unit]) -> list[list[Unit]]:
    """Units that share compiled code (a controller's law on one side: analytic or MuJoCo)
    in one group; the costliest first, as they are handed out in order (ideal
    backstepping's loops on jets take the longest to compile, then the most units)."""
    found: dict[tuple[str, bool], list[Unit]] = {}
    for unit in todo:
        found.setdefault((unit.controller, unit.engine == "analytic"), []).append(unit)
    return sorted(found.values(), key=lambda g: (g[0].controller == "ideal", len(g)),
                  reverse=True)


def run_unit(unit: Unit) -> float:
    """Run one unit; its wall time (s)."""
    from fuzzyctl.runner import rollout
    from fuzzyctl.spec import load_experiment

    started = time.perf_counter()
    config = load_experiment(unit.experiment, (f"simulation.duration={WARM_DURATION}",))
    if unit.engine == "analytic":
        rollout(config, backend="analytic", controller=unit.controller)
    else:
        rollout(config, backend="mujoco", controller=unit.controller, engine=unit.engine)
    return time.perf_counter() - started


def run_group(group: Sequence[Unit]) -> list[tuple[Unit, float | str]]:
    """Run the units of a group in order; each unit's seconds, or its error as text."""
    from fuzzyctl.gl import ensure_gl_backend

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
    name = f"{unit.experiment.replace('/', '_')}-{unit.controller}-{unit.engine}"
    return base / f"fuzzyctl-warm-{sources_stamp()[:16]}" / name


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
                f"{u.experiment} {u.controller} {u.engine}: {r}" for u, r in failed)
               if failed else ""))
    for unit, result in done:
        if not isinstance(result, str):
            try:
                marker_path(unit).parent.mkdir(parents=True, exist_ok=True)
                marker_path(unit).touch()
            except OSError:  # a read-only install: warming again next time is harmless
                pass
    return done


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m fuzzyctl.warmup [--engines analytic,compiled,callback] [--workers N]
    [--force]``: what ``make test`` runs before the tests."""
    import argparse
    import sys

    parser = argparse.ArgumentParser(prog="python -m fuzzyctl.warmup", description=main.__doc__)
    parser.add_argument("--engines", default=",".join(ENGINES),
                        help="comma-separated: analytic, compiled, callback (default: %(default)s)")
    parser.add_argument("--workers", type=int, default=None, help="processes (default: cores)")
    parser.add_argument("--force", action="store_true", help="warm even if marked warm")
    args = parser.parse_args(argv)
    engines = tuple(e for e in args.engines.split(",") if e)
    warm_cache(units(engines=engines), workers=args.workers, force=args.force,
               log=lambda line: print(line, file=sys.stderr, flush=True))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
