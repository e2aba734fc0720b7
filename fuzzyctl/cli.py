"""The ``fuzzyctl`` command line: list, check, run, reproduce, render, compare, view, sweep,
tune.

Every subcommand has ``--help``. Runs write ``results/<experiment>/<run-id>/`` (see
:mod:`fuzzyctl.outputs.results`); ``reproduce`` is what the README's main command runs.

``-q`` silences progress (bars and log lines) and keeps each command's result lines;
``-v`` adds detail (a run's engine, settings and files). Both, like ``--debug``, go before
or after the subcommand.

Exit status: 0 done; 1 a run did not succeed (diverged, or a sweep run failed); 2 a bad
input, refused with one line naming it and what to do (``--debug`` adds the traceback);
70 an internal error (a bug: one line, ``--debug`` for the traceback); 130 interrupted
(Ctrl-C; a run folder being written is left marked incomplete).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import time
import traceback
from pathlib import Path

from fuzzyctl.core.progress import set_quiet
from fuzzyctl.errors import FuzzyctlError
from fuzzyctl.laws.registry import law_entry, law_names
from fuzzyctl.outputs.gl import RenderingUnavailableError, ensure_gl_backend

# The command renders videos: choose MuJoCo's off-screen backend before mujoco is imported.
with contextlib.suppress(RenderingUnavailableError):
    ensure_gl_backend()

EPILOG = """examples:
  fuzzyctl list
  fuzzyctl run ex1_pendulum --backend mujoco
  fuzzyctl check robots/dmc_cartpole
  fuzzyctl run robots/geared_arm --backend mujoco
  fuzzyctl run ex2_tracking --step 0.005 --set simulation.noise_period=0.01
  fuzzyctl run ex1_pendulum --controller iafc --set iafc.projection=true --seed 3
  fuzzyctl run ex1_pendulum --controller examples/own_controller_laws.py:pd --backend mujoco
  fuzzyctl render results/ex1_pendulum/<run-id>
  fuzzyctl compare results/ex1_pendulum/<run-a> results/ex1_pendulum/<run-b>
  fuzzyctl view results/ex1_pendulum/<run-id>
  fuzzyctl sweep ex1_gains --out results/sweeps/ex1_gains
  fuzzyctl tune robots/two_link_arm --out results/tune/two_link_arm
  fuzzyctl reproduce --out results
"""


#: Exit status of a bad input, an internal error, and Ctrl-C (see the module docstring).
EXIT_BAD_INPUT, EXIT_INTERNAL, EXIT_INTERRUPTED, EXIT_BROKEN_PIPE = 2, 70, 130, 141


def _debug_option(default: object) -> argparse.ArgumentParser:
    """A parent parser with ``--debug``, ``-v`` and ``-q`` (on the main parser and on
    every subcommand)."""
    parent = argparse.ArgumentParser(add_help=False)
    parent.add_argument("--debug", action="store_true", default=default,
                        help="on an error, show the Python traceback too")
    loud = parent.add_mutually_exclusive_group()
    loud.add_argument("-v", "--verbose", action="store_true", default=default,
                      help="more detail: a run's engine, settings and files")
    loud.add_argument("-q", "--quiet", action="store_true", default=default,
                      help="no progress bars or lines; only each command's result")
    return parent


class _SubParsers(argparse._SubParsersAction):
    """Subparsers that all take ``--debug`` (after the subcommand as well as before)."""

    def add_parser(self, name: str, **kwargs) -> argparse.ArgumentParser:
        kwargs["parents"] = [*kwargs.get("parents", ()), _debug_option(argparse.SUPPRESS)]
        return super().add_parser(name, **kwargs)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fuzzyctl",
        description="Adaptive fuzzy backstepping control (Ho, Wong & Rad 2008) on analytic "
        "plants and MuJoCo physics.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
        parents=[_debug_option(False)],
    )
    from fuzzyctl import __version__

    parser.add_argument("--version", action="version", version=f"fuzzyctl {__version__}")
    parser.register("action", "parsers", _SubParsers)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("list", help="list experiments, plant specs, sweeps, models and "
                       "controllers",
                       description="List the shipped experiment files, plant specs, sweeps, "
                       "MJCF models and "
                       "controllers.")
    p.set_defaults(func=cmd_list)

    p = sub.add_parser("check", help="validate an experiment or plant spec without running it",
                       description="Load an experiment or plant spec (a name such as "
                       "robots/dmc_cartpole, or a path to a TOML file), check its MuJoCo side "
                       "(model file, joint, actuator, steps, x0, input sign) and print what "
                       "was derived for it: order, memberships and gains. Runs nothing.")
    p.add_argument("experiment", help="experiment name (e.g. robots/geared_arm) or TOML path")
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="KEY=VALUE", help="override a config value, as for `run`")
    p.set_defaults(func=cmd_check)

    p = sub.add_parser("run", help="run one experiment and write its results folder",
                       description="Run one experiment (a name from `fuzzyctl list` or a "
                       "path to a TOML file) and write results/<experiment>/<run-id>/ with "
                       "config, manifest, trajectory.npz, metrics.json, plots and (MuJoCo) "
                       "a video.")
    p.add_argument("experiment", help="experiment name (e.g. ex1_pendulum) or TOML path")
    p.add_argument("--backend", choices=("analytic", "mujoco"), default=None,
                   help="analytic ODE plant or MuJoCo physics (default: analytic, or mujoco "
                   "for a plant spec without an analytic plant)")
    p.add_argument("--controller", default=None, metavar="NAME",
                   help="afbc = the paper's law, iafc = Wang's IAFC, ideal = exact-model "
                   "backstepping, or a law of your own: package.module:factory or "
                   "path/to/file.py:factory (default: the experiment's own)")
    p.add_argument("--seed", type=int, help="noise (and IAFC init) seed")
    p.add_argument("--duration", type=float, help="horizon in seconds")
    p.add_argument("--step", type=float, help="integration / physics step in seconds")
    p.add_argument("--transient", type=float, metavar="SECONDS",
                   help="judge tracking and actuation from this time on (default: derived "
                        "from the design's settling time; the same as --set "
                        "verdict.transient=SECONDS)")
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="KEY=VALUE",
                   help="override any config value, e.g. afbc.steps.1.k=6 (repeatable; "
                   "values are TOML: 1.5, true, \"rk4\", [1, 2])")
    p.add_argument("--out", default="results", help="results root (default: results)")
    p.add_argument("--no-video", action="store_true", help="skip the MuJoCo video")
    _video_options(p)
    p.add_argument("--engine", choices=("compiled", "callback"), default=None,
                   help="MuJoCo only: the compiled loop (compiled, the default for a law "
                   "with a compiled kernel) or a Python loop with the controller inside "
                   "MuJoCo's control callback (callback, the default for a law written in "
                   "Python); the same numbers bit for bit, the callback engine slower")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("reproduce", help="reproduce the paper: figures, IAE table, videos",
                       description="Reproduce the paper's examples: Figs. 3-8 and the IAE "
                       "table (analytic), the IAFC survival study, and Examples 1 and 3 in "
                       "MuJoCo with videos, all under --out.")
    p.add_argument("--out", default="results", help="results root (default: results)")
    p.add_argument("--quick", action="store_true",
                   help="short horizons (a smoke test, minutes -> seconds)")
    p.set_defaults(func=cmd_reproduce)

    p = sub.add_parser("render", help="render the video of a saved MuJoCo run",
                       description="Render video.mp4 for a saved MuJoCo run folder "
                       "(offscreen, EGL), from its trajectory.npz and config.json.")
    p.add_argument("run_dir", type=Path, help="a results/<experiment>/<run-id> folder")
    _video_options(p)
    p.add_argument("--output", type=Path, help="MP4 path (default: RUN_DIR/video.mp4)")
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("compare", help="overlay saved runs: one figure, one metric table",
                       description="Overlay two or more saved run folders in one figure "
                       "(outputs, tracking error, control, the cart) and one metric table "
                       "(verdict, IAE, max |e|, max |u|), written to a new folder "
                       "OUT/compare/<time>-<n>-runs/ (compare.png/.svg/.md/.csv/.parquet).")
    p.add_argument("runs", nargs="+", type=Path, help="results/<experiment>/<run-id> folders")
    p.add_argument("--out", default="results", help="results root (default: results)")
    p.add_argument("--title", help="the figure's title")
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser("view", help="replay a saved MuJoCo run in MuJoCo's viewer",
                       description="Replay a saved run folder in MuJoCo's interactive viewer "
                       "(needs a display; on a headless machine it says so and exits 2: use "
                       "`fuzzyctl render` there).")
    p.add_argument("run_dir", type=Path, help="a results/<experiment>/<run-id> folder")
    p.add_argument("--speed", type=float, default=1.0, help="replay speed (default 1: real "
                   "time)")
    p.add_argument("--once", action="store_true", help="play once instead of looping")
    p.set_defaults(func=cmd_view)

    from fuzzyctl.sweep.run import add_sweep_parser

    add_sweep_parser(sub)  # `fuzzyctl sweep FILE ...`; sets its own func
    from fuzzyctl.studies.tuning import add_tune_parser

    add_tune_parser(sub)  # `fuzzyctl tune SPEC ...`; sets its own func (Optuna: lazily)
    return parser


def _video_options(p: argparse.ArgumentParser) -> None:
    """--fps, --width, --height of a video (``run`` and ``render``)."""
    p.add_argument("--fps", type=float, default=30, help="video frames per second (default 30)")
    p.add_argument("--width", type=int, default=640,
                   help="video width in pixels, even (default 640)")
    p.add_argument("--height", type=int, default=480,
                   help="height of the video's 3D view in pixels, even (default 480; the "
                   "plot strip adds 3/8 of it below)")


def cmd_list(args: argparse.Namespace) -> int:
    from fuzzyctl.config.experiment import (
        available_experiments,
        experiments_dir,
        read_experiment_data,
    )
    from fuzzyctl.config.spec import load_experiment
    from fuzzyctl.plants.mujoco.models import available_models

    print("experiments:")
    for name in available_experiments():
        cfg = load_experiment(name)
        backends = "analytic" + (", mujoco" if cfg.mujoco else "")
        print(f"  {name:22s} [{backends}] {cfg.description}")
    specs = sorted(experiments_dir().glob("robots/*.toml"))
    if specs:
        print("robots (plant specs in experiments/robots/, MuJoCo only; `fuzzyctl check` "
              "shows what is derived):")
        for path in specs:
            name = f"robots/{path.stem}"
            description = read_experiment_data(path).get("description", "")
            print(f"  {name:22s} [mujoco] {description}")
    from fuzzyctl.config.toml import read_toml
    from fuzzyctl.sweep.spec import sweeps_dir

    sweeps = sorted(sweeps_dir().glob("*.toml"))
    if sweeps:
        print("sweeps (`fuzzyctl sweep NAME --out DIR`):")
        for path in sweeps:
            print(f"  {path.stem:22s} {read_toml(path).get('description', '')}")
    print("models:\n  " + "\n  ".join(available_models()))
    print("controllers:")
    for name in law_names():
        print(f"  {name:22s} {law_entry(name).description}")
    print("  or a law of your own: --controller package.module:factory or "
          "path/to/file.py:factory")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from fuzzyctl.analysis.metrics import numbers_text
    from fuzzyctl.config.spec import load_experiment
    from fuzzyctl.runner import run_experiment, with_cli_settings

    overrides = tuple(args.overrides) + ((f"verdict.transient={args.transient}",)
                                         if args.transient is not None else ())
    config = load_experiment(args.experiment, overrides)
    config = with_cli_settings(config, seed=args.seed, duration=args.duration, step=args.step)
    backend = args.backend or config.default_backend
    record = run_experiment(  # checks everything before it makes the results folder
config, backend=backend, controller=args.controller,
                            out=args.out, video=not args.no_video, progress=True,
                            argv=sys.argv, engine=args.engine, fps=args.fps,
                            width=args.width, height=args.height)
    m, meta = record.metrics, record.trajectory.meta
    print(f"{config.name}: {m['summary']} ({record.trajectory.message})")
    if args.quiet:
        return 0 if m["success"] else 1
    for warning in m.get("warnings") or ():
        print(f"  warning: {warning}")
    print("  " + numbers_text(m))
    print(f"  engine: {engine_text(meta)}")
    if args.verbose:
        step = meta.get("timestep", config.simulation.step)
        print(f"  controller: {meta.get('controller')} ({meta.get('law')}), backend: "
              f"{backend}, step: {step:g} s, seed: {config.simulation.seed}"
              + (f", integrator: {meta['integrator']}" if "integrator" in meta else ""))
        for name in record.files:
            print(f"  wrote {record.path / name}")
    print(f"  results: {record.path}")
    return 0 if m["success"] else 1


def engine_text(meta: dict) -> str:
    """Which engine ran a trajectory and how its law ran, in words."""
    engine = meta.get("engine", "compiled")
    law = meta.get("law_engine", "python" if engine == "python" else "compiled")
    where = {"compiled": "the compiled loop", "callback": "MuJoCo's control callback",
             "python": "the Python loop"}.get(engine, engine)
    how = "its compiled kernel" if law == "compiled" else "in Python (no compiled kernel)"
    return f"{engine} ({where}; the law {how})"


def cmd_check(args: argparse.Namespace) -> int:
    from fuzzyctl.config.spec import check_spec

    print(check_spec(args.experiment, tuple(args.overrides)).text())
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    from fuzzyctl.core.io import writable_dir
    from fuzzyctl.studies.reproduce import reproduce_all

    writable_dir(args.out)  # before anything runs
    started = time.perf_counter()
    summary = reproduce_all(Path(args.out), quick=args.quick)
    print(summary["text"])
    print(f"done in {time.perf_counter() - started:.0f} s; results under {args.out}/")
    return 0


def cmd_render(args: argparse.Namespace) -> int:
    from fuzzyctl.studies.reproduce import render_run

    path = render_run(args.run_dir, fps=args.fps, width=args.width, height=args.height,
                      output=args.output)
    print(f"video: {path}")
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from fuzzyctl.outputs.compare import compare_runs

    result = compare_runs(args.runs, out=args.out, title=args.title)
    print(result.text, end="")
    print(f"figure and table: {result.path}")
    return 0


def cmd_view(args: argparse.Namespace) -> int:
    from fuzzyctl.outputs.viewer import view_run

    view_run(args.run_dir, speed=args.speed, loop=not args.once)
    return 0


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status (see the module docstring)."""
    args = _parser().parse_args(argv)
    was_quiet = set_quiet(bool(args.quiet))
    try:
        return args.func(args)
    except KeyboardInterrupt:
        if argv is None:  # the program itself
            _interrupt_handled()
        return _fail(args, "interrupted", EXIT_INTERRUPTED)
    except BrokenPipeError:  # `fuzzyctl list | head`: the reader left; say nothing
        with contextlib.suppress(OSError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_BROKEN_PIPE
    except FuzzyctlError as exc:
        return _fail(args, f"error: {exc}", EXIT_BAD_INPUT)
    except MemoryError:
        return _fail(args, "error: out of memory; shorten the run (--duration) or lengthen "
                     "its step (--step)", EXIT_BAD_INPUT)
    except OSError as exc:  # e.g. a disk that filled up while writing
        where = f": {exc.filename}" if exc.filename else ""
        return _fail(args, f"error: {exc.strerror or exc}{where}", EXIT_BAD_INPUT)
    except Exception as exc:  # noqa: BLE001  (one line; --debug shows the traceback)
        return _fail(args, f"internal error: {type(exc).__name__}: {exc} (a bug in fuzzyctl; "
                     "rerun with --debug and report the traceback)", EXIT_INTERNAL)
    finally:
        set_quiet(was_quiet)


def _interrupt_handled() -> None:
    """Let the process exit with our status 130: CPython exits by SIGINT instead when the
    interrupt passed through an embedded evaluation on its way here (numba importing scipy
    inside MuJoCo's control callback does), although it was handled."""
    with contextlib.suppress(Exception):  # a CPython flag (without it: killed by SIGINT)
        import ctypes

        ctypes.c_int.in_dll(ctypes.pythonapi, "_Py_UnhandledKeyboardInterrupt").value = 0


def _fail(args: argparse.Namespace, message: str, code: int) -> int:
    """Print ``fuzzyctl: <message>`` on one line (and the traceback with --debug)."""
    if getattr(args, "debug", False):
        traceback.print_exc()
    print("fuzzyctl: " + " ".join(message.split()), file=sys.stderr)
    return code


if __name__ == "__main__":
    sys.exit(main())
