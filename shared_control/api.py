"""The Python interface: a scenario, a trial, its metrics and signals with their units, a study.

The functions here are thin: each calls the module that implements it (named in its docstring) and
adds no model of its own. ``import shared_control`` re-exports them (lazily: the import itself
loads nothing heavy and changes nothing). Every function that loads a scenario or runs a trial
first configures numba's kernel cache as the ``shared-control`` command does
(:func:`shared_control.configure_numba_cache`), so a notebook needs no set-up call.

Values are immutable: :class:`~shared_control.scenario.Scenario` is a frozen dataclass; a changed
scenario is a new one, made by :func:`replace` (keys as in a scenario file, re-validated by the
same parser) or by its ``with_gains`` / ``with_seed`` / ``with_operator``.

Units: SI throughout. A metric's unit is read from its name's suffix (``task_time_s``,
``hidden_mean_N``; :func:`unit`); a signal's from :data:`SIGNAL_UNITS` (one unit, or one per
component where they differ). Frames: world (task) frame unless :data:`SIGNAL_UNITS`'s source,
:data:`shared_control.trial.signals.SIGNALS`, says otherwise.

pandas is optional: :func:`trial_frame` and :meth:`StudyRun.frame` need it and say so if it is missing.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray

    from shared_control.scenario import Scenario
    from shared_control.study.design import StudyDesign
    from shared_control.study.runner import RunSummary
    from shared_control.trial import TrialResult

__all__ = ["SIGNAL_UNITS", "StudyRun", "load_scenario", "replace", "run_study", "run_trial", "trial_frame",
           "trial_metrics", "trial_signals", "unit"]

_POSE = ("m", "m", "m", "rad", "rad", "rad")           # a pose error [dx dy dz dthx dthy dthz]
_WRENCH = ("N", "N", "N", "N m", "N m", "N m")
_STIFF = ("N/m", "N/m", "N/m", "N m/rad", "N m/rad", "N m/rad")

#: Unit of each per-tick signal of :data:`shared_control.trial.signals.SIGNALS` (same keys; a tuple
#: gives one unit per component where they differ, "" is dimensionless: flags, ratios, unit vectors).
SIGNAL_UNITS: dict[str, str | tuple[str, ...]] = {
    "depth_m": "m", "p_peg": "m", "f_env": "N", "contact": "", "t_env": "N m", "f_ft": "N", "t_ft": "N m",
    "w_env_sensed": _WRENCH, "w_ft_sensed": _WRENCH, "ft_force_over": "", "slave_power": "W",
    "f_felt": "N", "f_fb": "N", "f_guid": "N", "f_fb_link": "N", "t_felt": "N m", "t_fb": "N m", "t_guid": "N m",
    "f_guid_slave": _WRENCH, "axis": "", "f_hand": "N", "v_master": "m/s",
    "w_master": "rad/s", "p_master": "m", "r_master": "rad", "gain_diag": _STIFF, "gain_scale": "",
    "cov": tuple(f"{a} {b}" if a != b else f"{a}^2" for a in _POSE for b in _POSE),  # row-major (6, 6), hole frame
    "est_valid": "", "est_err": _POSE, "nees": "", "stiffness": _STIFF, "qpos": "rad", "R_peg": "",
    "T_world_hole_est": tuple("m" if c == 3 and r < 3 else "" for r in range(4) for c in range(4)),  # row-major (4, 4)
    "vision": "", "energy": ("J", "J", "J", "J", ""), "energy_slave": ("J", "J", ""), "drift": _POSE,
}


def _configure() -> None:
    from shared_control import configure_numba_cache

    configure_numba_cache()


# ------------------------------------------------------------------------------------ scenarios
def load_scenario(scenario: str | Path) -> Scenario:
    """Read and validate a scenario: a TOML file, or a shipped name (``"lab_6dof"``).

    :func:`shared_control.scenario.load_scenario` (every default filled in; a bad file raises a
    :class:`~shared_control.errors.ScenarioError` naming the file, the key and the value).
    """
    _configure()
    from shared_control.scenario import load_scenario as load

    return load(scenario)


def replace(scenario: Scenario, changes: Mapping[str, Any] | None = None, /, **keys: Any) -> Scenario:
    """A new scenario with keys changed, validated again by the scenario file's own parser.

    Keys are a scenario file's dotted keys (``"world.clearance_m"``, ``"perception.scales.hand_eye"``,
    ``"channel.forward.delay_s"``), in ``changes`` or as keywords with ``__`` for the dot
    (``world__clearance_m=2e-4``); values as in the file (SI, the unit in the key's name; a list for
    a vector). ``scenario.seed``, ``guidance.mode`` and ``operator.profile`` (a path or a shipped
    name) may be set too. The key is checked against the schema
    (:func:`shared_control.study.design.scenario_schema`) and the whole scenario is parsed again
    (:func:`shared_control.scenario.parse_scenario`), so a value a file may not hold is refused with
    the same message. ``scenario`` is unchanged.
    """
    _configure()
    from shared_control.errors import ScenarioError
    from shared_control.scenario import parse_scenario
    from shared_control.study.design import NOT_SWEPT, _thaw, check_key, resolve_operator

    items = dict(changes or {})
    items.update({k.replace("__", "."): v for k, v in keys.items()})
    if not scenario.data_json:
        raise ScenarioError(f"replace: scenario {scenario.name!r} was not made by the scenario parser (no file data); "
                            "load it with shared_control.load_scenario")
    data = json.loads(scenario.data_json)
    # what with_seed / with_gains / with_operator changed since the data was parsed
    data.setdefault("scenario", {})["seed"] = scenario.seed
    data.setdefault("guidance", {})["mode"] = scenario.guidance.mode
    data.setdefault("operator", {})["profile"] = scenario.operator_profile
    base = Path(scenario.source).resolve().parent
    if parse_scenario(json.loads(json.dumps(data)), scenario.source, base).digest() != scenario.digest():
        raise ScenarioError(f"replace: scenario {scenario.name!r} was changed outside replace() and its with_* "
                            "methods (dataclasses.replace?); its keys cannot be re-validated; change it with "
                            "shared_control.replace only")
    for key, value in items.items():
        if key not in NOT_SWEPT:
            try:
                check_key(key)
            except ScenarioError as exc:
                raise ScenarioError(str(exc).replace("--sweep ", "replace: ", 1)) from None
        if key == "operator.profile":
            value = str(resolve_operator(value))
        node = data
        *tables, last = key.split(".")
        for t in tables:
            node = node.setdefault(t, {})
        node[last] = _thaw(value)
    try:
        return parse_scenario(data, scenario.source, base)
    except ScenarioError as exc:
        shown = ", ".join(f"{k} = {v!r}" for k, v in items.items())
        raise ScenarioError(f"replace({shown}): {exc}") from None


# --------------------------------------------------------------------------------------- trials
def run_trial(scenario: Scenario | str | Path, *, gains: str | None = None, operator: str | Path | None = None,
              seed: int | None = None) -> TrialResult:
    """Run one trial (:func:`shared_control.trial.run_trial`); deterministic for the same inputs.

    ``scenario``: a :class:`~shared_control.scenario.Scenario` or what :func:`load_scenario` takes;
    ``gains`` (``none``, ``fixed``, ``precision``, ``thesis``), ``operator`` (a profile file or a
    shipped name such as ``"careful_expert"``) and ``seed`` override the scenario's. The result
    holds ``status``, ``reason``, ``metrics`` (:func:`trial_metrics`) and the per-tick ``signals``
    (:func:`trial_signals`, :func:`trial_frame`).
    """
    _configure()
    from shared_control.study.design import resolve_operator
    from shared_control.trial import run_trial as run

    sc = scenario if not isinstance(scenario, (str, Path)) else load_scenario(scenario)
    return run(sc, gains=gains, operator_path=resolve_operator(operator) if operator is not None else None, seed=seed)


def unit(name: str) -> str:
    """The unit of a metric (from its name's suffix, :func:`shared_control.study.stats_tables.unit`) or
    of a signal with one unit (:data:`SIGNAL_UNITS`); ``""``: dimensionless."""
    u = SIGNAL_UNITS.get(name)
    if isinstance(u, str):
        return u
    if u is not None:
        from shared_control.errors import InputError

        raise InputError(f"unit({name!r}): the signal's components have different units; see SIGNAL_UNITS[{name!r}]")
    from shared_control.study.stats_tables import unit as metric_unit

    return metric_unit(name)


def trial_metrics(result: TrialResult) -> dict[str, tuple[Any, str]]:
    """The trial's metrics as ``{name: (value, unit)}`` (:mod:`shared_control.metrics` defines them)."""
    return {k: (v, unit(k)) for k, v in result.metrics.items()}


def _check_names(names: Iterable[str] | None) -> list[str]:
    from shared_control.errors import InputError
    from shared_control.trial.signals import SIGNALS

    chosen = list(SIGNALS) if names is None else list(names)
    bad = [n for n in chosen if n not in SIGNALS]
    if bad:
        raise InputError(f"trial_signals: unknown signal(s) {', '.join(map(repr, bad))}; allowed: {', '.join(SIGNALS)}")
    return chosen


def trial_signals(result: TrialResult, names: Iterable[str] | None = None) -> dict[str, NDArray[np.float64]]:
    """The trial's per-tick signals (the filled rows), ``{name: array (ticks, *shape)}``, and ``"t_s"``,
    the trial time of each row [s]; ``names``: a subset of
    :data:`shared_control.trial.signals.SIGNALS` (default: all). Arrays are read-only views."""
    chosen = _check_names(names)
    out = {"t_s": result.signals.t_s}
    out.update({n: result.signals[n] for n in chosen})
    for a in out.values():
        a.flags.writeable = False
    return out


def _pandas(what: str) -> Any:
    try:
        import pandas
    except ImportError:
        from shared_control.errors import InputError

        raise InputError(f"{what}: pandas is not installed (pip install pandas); the arrays need no pandas") from None
    return pandas


def trial_frame(result: TrialResult, names: Iterable[str] | None = None) -> Any:
    """The signals as a pandas DataFrame indexed by ``t_s``: one column per component (``f_env[0]``,
    ``cov[1,2]``, row-major), their units in ``frame.attrs["units"]`` (``{column: unit}``)."""
    import numpy as np

    pd = _pandas("trial_frame")
    cols: dict[str, Any] = {}
    units: dict[str, str] = {}
    for n, a in trial_signals(result, names).items():
        if n == "t_s":
            continue
        u = SIGNAL_UNITS[n]
        if a.ndim == 1:
            cols[n], units[n] = a, str(u)
            continue
        for i, idx in enumerate(np.ndindex(*a.shape[1:])):
            c = f"{n}[{','.join(map(str, idx))}]"
            cols[c], units[c] = a[(slice(None), *idx)], (u[i] if isinstance(u, tuple) else u)
    frame = pd.DataFrame(cols, index=pd.Index(result.signals.t_s, name="t_s"))
    frame.attrs["units"] = units
    return frame


# --------------------------------------------------------------------------------------- studies
@dataclass(frozen=True)
class StudyRun:
    """A study run by :func:`run_study`: its folder, its results store, its design and what the run did."""

    out: Path
    db: Path
    design: StudyDesign
    summary: RunSummary

    def records(self) -> list[dict[str, Any]]:
        """Every stored trial with all columns (:meth:`shared_control.study.store.ResultsStore.rows`)."""
        from shared_control.study.store import ResultsStore

        with ResultsStore.open(self.db) as st:
            return st.rows()

    def frame(self) -> Any:
        """The store as a pandas DataFrame, one row per trial and one column per metric (the columns of
        ``shared-control export``, :func:`shared_control.study.export.table`); units of the metric
        columns in ``frame.attrs["units"]``."""
        from shared_control.study.export import table

        pd = _pandas("StudyRun.frame")
        cols, rows = table(self.records())
        cols = list(dict.fromkeys(cols))  # the metric "status" repeats the column of that name
        frame = pd.DataFrame(rows, columns=cols)
        frame.attrs["units"] = {c: unit(c) for c in cols if unit(c)}
        return frame

    def report(self) -> Any:
        """Write and return the statistics report (tables, Markdown, JSON, plots) next to the store
        (:func:`shared_control.study.report.write_report`, as ``shared-control report DB``)."""
        from shared_control.study.report import write_report

        return write_report(self.db)


def _toml(v: Any) -> str:
    """A value as TOML text for ``--sweep`` (numbers exactly, strings quoted, lists bracketed)."""
    if hasattr(v, "item") and not isinstance(v, (list, tuple)):  # a numpy scalar
        v = v.item()
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(int(v))
    if isinstance(v, float):
        return repr(float(v))  # shortest round-trip text; inf and nan as TOML writes them
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    from shared_control.errors import InputError

    raise InputError(f"run_study: sweep value {v!r}: expected a number, a boolean, a string or a list of them")


def run_study(scenario: str | Path, *, gains: Sequence[str] = ("none", "fixed", "precision"),
              operators: Sequence[str | Path] | None = None, trials: int = 3, seed: int | None = None,
              sweeps: Mapping[str, Sequence[Any]] | None = None, out: str | Path | None = None,
              jobs: int | None = None, cluster: str | None = None, record: str = "none",
              progress: bool = True) -> StudyRun:
    """Run a study as ``shared-control compare`` does, with the same checks, store and resume.

    Every gain mode x operator x sweep value x seed of ``scenario`` (a file or a shipped name),
    paired by seed (:func:`shared_control.study.design.build_design`), into
    ``out/results.sqlite`` (default ``logs/studies/<scenario name>``; a store there is resumed:
    trials already in it are not run again). ``sweeps``: ``{dotted key: values}``;
    ``operators``: profile files or shipped names (default: the shipped profiles that fit the
    master); ``jobs``: local worker processes (default: all cores); ``cluster``: a Dask address
    (``"local"``, ``"tcp://HOST:PORT"``, a scheduler file; README, "Beyond one machine");
    ``record``: ``none``, ``failures`` or ``all``; ``progress``: the progress line on stderr.
    The report is not written (:meth:`StudyRun.report`).
    """
    _configure()
    from shared_control.commands import compare
    from shared_control.errors import InputError

    for name, value in (("trials", trials), ("seed", seed), ("jobs", jobs)):
        if value is not None and (isinstance(value, bool) or not isinstance(value, int)):
            raise InputError(f"run_study: {name} = {value!r}: expected a whole number")
    argv = [str(scenario), f"--gains={','.join(gains)}", f"--trials={trials}", f"--record={record}"]
    for key, values in (sweeps or {}).items():
        argv.append(f"--sweep={key}=" + ",".join(_toml(v) for v in values))
    for flag, given in (("--seed", seed), ("--out", out), ("--jobs", jobs), ("--cluster", cluster)):
        if given is not None:
            argv.append(f"{flag}={given}")
    if operators is not None:
        argv += ["--operators", ",".join(map(str, operators))]
    parser = argparse.ArgumentParser(prog="shared_control.run_study", add_help=False, exit_on_error=False)
    compare.add_arguments(parser)
    try:
        args = parser.parse_args(argv)
    except argparse.ArgumentError as exc:
        raise InputError(f"run_study: {exc}") from None
    prepared = compare.prepare(args)
    summary, _ = compare.run_prepared(prepared, quiet=not progress, cluster=cluster)
    return StudyRun(out=prepared.out, db=prepared.db, design=prepared.design, summary=summary)
