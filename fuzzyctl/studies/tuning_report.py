"""What ``fuzzyctl tune`` writes (:func:`write_results`), every file atomically.

In the output folder, beside Optuna's ``study.journal``:

* ``<name>_tuned.toml``: the spec as written plus the best trial's [afbc] keys, with a
  header saying how it was tuned (only when a trial is feasible);
* ``trials.json``: every finished trial (its values, each run's verdict and IAE), the
  search space with its reasons, the robustness set;
* ``best.md``: the best trial's runs beside the derived design's, and its values;
* ``trials.png`` (and ``.svg``): each trial's mean IAE, feasible or not, the best so far;
* ``config.json``: the tuned (else the derived) design's full config;
* ``manifest.json``: seed, trial counts, command, wall time and package versions.
"""

from __future__ import annotations

import json
import math
import re
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from fuzzyctl.config.experiment import ExperimentConfig
from fuzzyctl.config.toml import parse_toml
from fuzzyctl.core.data import from_data, to_data
from fuzzyctl.core.io import write_json, write_text
from fuzzyctl.outputs.provenance import DEFAULT_PACKAGES, run_metadata

PACKAGES = (*DEFAULT_PACKAGES, "optuna")


def write_results(out: Path, setup, records: list[dict[str, Any]], best: dict | None, *,
                  seed: int, count: int, previous: int, argv: Sequence[str] | None,
                  wall_time: float) -> tuple[list[str], Path | None]:
    """Write the module docstring's files to ``out``; returns their names and the tuned
    spec's path (None without a feasible trial)."""
    from fuzzyctl.config.spec import design
    from fuzzyctl.outputs.plots import figure_files, save_figure
    from fuzzyctl.studies.tuning import SEARCH, with_design

    files: list[str] = []
    spec_path = None
    derived = next((r for r in records if r["derived"]), None)
    values = best["params"] if best is not None else {}
    tuned_raw = with_design(setup.raw, setup.designed, values)
    if best is not None:
        tuned_raw["name"] = f"{setup.name}_tuned"
        tuned_raw["description"] = (str(setup.raw.get("description", setup.name))
                                    + " (tuned design)")
        spec_path = out / f"{setup.name}_tuned.toml"
        write_text(spec_path, spec_header(setup, best, derived, len(records), argv)
                   + toml_text(tuned_raw))
        files.append(spec_path.name)
    write_json(out / "trials.json", {
        "spec": setup.spec, "name": setup.name, "seed": seed,
        "search": [dict(p.to_data(), why=_why(p.name, p.step, SEARCH)) for p in setup.space],
        "robustness": {"runs": list(setup.robustness.names()),
                       "payload_body": setup.body, "push": setup.push,
                       **{k: v for k, v in vars(setup.robustness).items()}},
        "best": None if best is None else best["number"], "trials": _finite(records)})
    write_text(out / "best.md", best_markdown(setup, best, derived, len(records)))
    save_figure(plot_trials(records, title=f"{setup.name}: tuning, {len(records)} trials"),
                out / "trials.png")
    config = from_data(ExperimentConfig, design(tuned_raw))
    write_json(out / "config.json", to_data(config))
    files += ["trials.json", "best.md", *figure_files("trials.png"), "config.json",
              "manifest.json"]
    write_json(out / "manifest.json", {
        "spec": setup.spec, "seed": seed, "trials_now": count, "trials_before": previous,
        "trials": len(records), "feasible": sum(r["feasible"] for r in records),
        "best": None if best is None else {"number": best["number"], "iae": best["iae"]},
        "command": list(argv) if argv is not None else sys.argv,
        "wall_time_s": round(wall_time, 3), "files": files,
        "metadata": run_metadata(packages=PACKAGES)})
    return files, spec_path


def _why(name: str, step: int, search) -> str:
    which = "first" if step == 0 else "last"
    return next((why for w, key, _f, why in search if key == name and w == which),
                next(why for _w, key, _f, why in search if key == name))


def _finite(data: Any) -> Any:
    """``data`` with NaN and infinities as None (JSON has neither)."""
    if isinstance(data, float):
        return data if math.isfinite(data) else None
    if isinstance(data, Mapping):
        return {k: _finite(v) for k, v in data.items()}
    if isinstance(data, list | tuple):
        return [_finite(v) for v in data]
    return data


# ------------------------------------------------------------------ the tuned spec


def spec_header(setup, best: Mapping, derived: Mapping | None, trials: int,
                argv: Sequence[str] | None) -> str:
    """The tuned spec's comment lines: how it was tuned and what it scored."""
    from fuzzyctl.outputs.provenance import package_versions, utc_timestamp

    versions = package_versions(("fuzzyctl", "optuna", "mujoco"))
    command = " ".join(["fuzzyctl", *(list(argv or sys.argv)[1:])])
    r = setup.robustness
    what = {"nominal": "the nominal robot",
            "noise": f"output noise (std {r.noise_std:g}, a draw every {r.noise_period:g} s)",
            "push": ("no push (no axis moves the joints)" if setup.push is None else
                     f"a push on {setup.body} at t = {setup.push['start']:g} s (at most "
                     f"{r.push_speed:g} rad/s or m/s on a joint)")}
    runs = ", ".join(what.get(name, f"{name} (on {setup.body})")
                     for name in setup.robustness.names())
    before = ("the derived design: infeasible" if derived is None or not derived["feasible"]
              else f"the derived design: {derived['iae']:.4g}")
    lines = [
        f"Tuned design of {setup.spec}, written by `{command}`",
        f"({utc_timestamp()}; fuzzyctl {versions['fuzzyctl']}, Optuna {versions['optuna']}, "
        f"MuJoCo {versions['mujoco']}).",
        "Optuna's TPE searched, per joint, k of step 1 and k, lam, rate_psi, rate_theta of "
        "the last step, log-uniform within 1/4-4x (k) and 1/10-10x (the others) of the "
        f"derived values. Each trial ran {setup.horizon:g} s of: {runs}; it counts only if "
        "every run's verdict is a success.",
        f"Best of {trials} trials: trial {best['number']}, mean IAE {best['iae']:.4g} "
        f"(summed over the joints; {before}).",
        "The [afbc] keys below replace the derived ones; the rest of each design is still "
        "derived from the model. The search's report (trials.json, best.md, trials.png) is "
        "in the --out folder; the same command, seed and versions redo it.",
    ]
    import textwrap

    return "".join(f"# {line}\n" for text in lines for line in textwrap.wrap(text, 88)) + "\n"


_BARE = re.compile(r"^[A-Za-z0-9_-]+$")


def _key(key: str) -> str:
    return key if _BARE.match(key) else json.dumps(key)


def _value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        if isinstance(value, float) and not math.isfinite(value):
            raise ValueError(f"TOML has no {value}")
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, Mapping):
        return "{ " + ", ".join(f"{_key(k)} = {_value(v)}" for k, v in value.items()) + " }"
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    raise ValueError(f"cannot write {type(value).__name__} {value!r} as TOML")


def _is_tables(value: Any) -> bool:
    return isinstance(value, list) and bool(value) and all(isinstance(v, Mapping)
                                                           for v in value)


def _table(data: Mapping[str, Any], path: list[str], out: list[str]) -> None:
    plain = {k: v for k, v in data.items()
             if not isinstance(v, Mapping) and not _is_tables(v)}
    out += [f"{_key(k)} = {_value(v)}" for k, v in plain.items()]
    for k, v in data.items():
        if isinstance(v, Mapping):
            plain_inside = any(not isinstance(w, Mapping) for w in v.values())
            if plain_inside or not v:  # a table of tables only needs no header of its own
                out += ["", f"[{'.'.join(map(_key, [*path, k]))}]"]
            _table(v, [*path, k], out)
        elif _is_tables(v):
            for entry in v:
                out += ["", f"[[{'.'.join(map(_key, [*path, k]))}]]"]
                _table(entry, [*path, k], out)


def toml_text(data: Mapping[str, Any]) -> str:
    """``data`` (parsed TOML: tables, arrays of tables, values) as TOML text; checked by
    parsing it back.

    Raises:
        ValueError: a value TOML cannot hold (NaN, an object), or text that does not read
            back as ``data``.
    """
    lines: list[str] = []
    _table(data, [], lines)
    text = "\n".join(lines).lstrip("\n") + "\n"
    if parse_toml(text, "the tuned spec") != json.loads(json.dumps(data)):
        raise ValueError("the TOML written does not read back as the data")
    return text


# ------------------------------------------------------------------ the report


def _cell(run: Mapping | None) -> str:
    if run is None:
        return "- | -"
    iae = "-" if run.get("iae") is None else f"{run['iae']:.4g}"
    return f"{'success' if run['success'] else 'FAILED'}: {run['summary']} | {iae}"


def best_markdown(setup, best: Mapping | None, derived: Mapping | None, trials: int) -> str:
    """``best.md``: the best trial's runs beside the derived design's, then its values."""
    lines = [f"# Tuning {setup.name} ({setup.spec})", "",
             f"{trials} trials; payload body {setup.body}; a trial counts only if every "
             "run succeeds; IAE summed over the joints (rad s for hinges).", ""]
    if best is None:
        lines += ["**No feasible trial**: every design failed at least one run "
                  "(trials.json lists each run's verdict).", ""]
    tuned = f"tuned (trial {best['number']})" if best is not None else "tuned (none)"
    lines += [f"| run | derived design: verdict | IAE | {tuned}: verdict | IAE |",
              "|---|---|---|---|---|"]
    for name in setup.robustness.names():
        lines.append(f"| {name} | {_cell((derived or {}).get('runs', {}).get(name))} | "
                     f"{_cell((best or {}).get('runs', {}).get(name))} |")

    def mean(record: Mapping | None) -> str:
        if record is None or record.get("iae") is None:
            return "-"
        return f"{record['iae']:.4g}" + ("" if record["feasible"] else " (infeasible)")

    lines += [f"| **mean IAE** | | {mean(derived)} | | {mean(best)} |", ""]
    if best is not None:
        lines += ["| key | joint | derived | tuned | searched |", "|---|---|---|---|---|"]
        for p in setup.space:
            lines.append(f"| `{p.key}` | {p.joint} | {p.derived:.4g} | "
                         f"{best['params'][p.key]:.4g} | {p.low:.3g} - {p.high:.3g} |")
        lines.append("")
    return "\n".join(lines)


def plot_trials(records: Sequence[Mapping[str, Any]], *, title: str):
    """Each trial's mean IAE (feasible: dots; infeasible: red crosses, their IAE not
    comparable), the best feasible so far as a step line, the derived design ringed."""
    import numpy as np

    from fuzzyctl.outputs.plots import _legend, new_figure, wrap_title

    fig, axes = new_figure(1, 1, width=7.0, row_height=3.2)
    ax = axes[0, 0]
    numbers = np.array([r["number"] for r in records], dtype=float)
    iae = np.array([np.nan if r["iae"] is None else r["iae"] for r in records])
    ok = np.array([bool(r["feasible"]) for r in records], dtype=bool)
    if ok.any():
        ax.plot(numbers[ok], iae[ok], "o", color="C0", label="feasible (every run succeeded)")
    if (~ok).any():
        ax.plot(numbers[~ok], iae[~ok], "x", color="C3",
                label="infeasible (a run failed;\nits IAE not comparable)")
    best, line = math.inf, []
    for value, good in zip(iae, ok, strict=True):
        if good and value < best:
            best = value
        line.append(best if math.isfinite(best) else np.nan)
    if ok.any():
        ax.step(numbers, line, where="post", color="k", linewidth=1.2, label="best so far")
    derived = [i for i, r in enumerate(records) if r["derived"] and np.isfinite(iae[i])]
    if derived:
        i = derived[0]
        ax.plot(numbers[i], iae[i], "o", markersize=12, markerfacecolor="none",
                color="C2", label="derived design")
    finite = iae[np.isfinite(iae)]
    if finite.size and finite.min() > 0 and finite.max() / finite.min() > 20:
        ax.set_yscale("log")
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("trial")
    ax.set_ylabel("mean IAE over the runs\n(rad s for hinges)")
    if len(records):
        _legend(ax)
    else:
        ax.text(0.5, 0.5, "no trial yet", ha="center", va="center", transform=ax.transAxes)
    fig.suptitle(wrap_title(title), fontsize=11)
    return fig


# ------------------------------------------------------------------ make reproduce

#: The shipped tuned specs (experiments/robots/<robot>_tuned.toml), each beside the spec
#: it was tuned from.
SHIPPED = ("robots/two_link_arm", "robots/dmc_reacher", "robots/jaco_arm")


def tuned_table(runs: Mapping[str, Mapping[str, Any]]) -> str:
    """``tuned.md`` of ``make reproduce``: each shipped robot's derived and tuned design
    side by side (verdict, IAE summed over the joints, saturation, sign changes of u per
    second). ``runs``: spec name -> that run's metrics (metrics.json)."""
    from fuzzyctl.analysis.metrics import totals

    lines = ["# Tuned designs against the derived ones", "",
             "Each robot's spec as derived, and its `<robot>_tuned.toml` from `fuzzyctl tune` "
             "(its header says how it was tuned), in the same nominal run; IAE summed over "
             "the joints (rad s), saturation as the share of the time the command sits at "
             "its limit (the worst joint), chattering as sign changes of u per second.", "",
             "| robot | design | verdict | IAE | saturation | chattering (1/s) |",
             "|---|---|---|---|---|---|"]
    for spec in SHIPPED:
        for name, design in ((spec, "derived"), (f"{spec}_tuned", "tuned")):
            m = runs.get(name)
            if m is None:
                continue
            iae = totals(m)["iae"]
            sat, hz = m.get("saturation_fraction"), m.get("chattering_hz")
            lines.append(
                f"| {spec.split('/')[-1]} | {design} | {m.get('summary', '?')} | "
                f"{'-' if iae is None else f'{iae:.4g}'} | "
                f"{'-' if sat is None else f'{100 * sat:.1f} %'} | "
                f"{'-' if hz is None else f'{hz:.3g}'} |")
    return "\n".join(lines) + "\n"
