"""Export a results store as a table: CSV (stdlib csv) or Parquet (pyarrow), one row per trial.

Columns: ``trial_id, study, scenario, scenario_digest, gains, operator, seed``, one ``sweep.<key>``
column per swept key, ``status, reason, wall_time_s, cpu_time_s, ticks, code_version, finished_utc``, then
one column per metric (the union over the trials, in the order they first appear; a trial without
that metric, e.g. an ``error``, has an empty cell / null). Metric names are the keys of
:func:`shared_control.metrics.compute_metrics`. A vector sweep value is written as its JSON text.

Parquet column types: booleans for true/false metrics, int64 for whole-number ones, float64
otherwise (NaN kept); the others are strings except ``seed`` and ``ticks`` (int64) and
``wall_time_s``, ``cpu_time_s`` (float64). Files go next to the database by default: ``results.csv``,
``results.parquet``.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

from shared_control.errors import InputError

FORMATS = ("csv", "parquet")
_FIRST = ("trial_id", "study", "scenario", "scenario_digest", "gains", "operator", "seed")
_AFTER = ("status", "reason", "wall_time_s", "cpu_time_s", "ticks", "code_version", "finished_utc")


def parse_formats(text: str) -> tuple[str, ...]:
    """``"csv,parquet"`` -> the checked formats."""
    items = [f.strip().lower() for f in text.split(",") if f.strip()]
    if not items:
        raise InputError(f"--export {text!r}: expected a comma-separated list of {', '.join(FORMATS)}")
    for f in items:
        if f not in FORMATS:
            raise InputError(f"--export {f!r}: unknown format; allowed: {', '.join(FORMATS)}")
    if "parquet" in items:
        try:
            import pyarrow  # noqa: F401
        except ImportError:
            raise InputError("--export parquet: pyarrow is not installed (pip install pyarrow)") from None
    return tuple(dict.fromkeys(items))


def table(rows: list[dict[str, Any]]) -> tuple[list[str], list[dict[str, Any]]]:
    """``(columns, flat rows)`` of store rows (:meth:`ResultsStore.rows`)."""
    sweep_keys: list[str] = []
    metric_keys: list[str] = []
    for r in rows:
        for k in r["sweep"] or {}:
            if k not in sweep_keys:
                sweep_keys.append(k)
        for k in r["metrics"] or {}:
            if k not in metric_keys:
                metric_keys.append(k)
    cols = list(_FIRST) + [f"sweep.{k}" for k in sweep_keys] + list(_AFTER) + metric_keys
    flat = []
    for r in rows:
        d = {k: r.get(k) for k in _FIRST + _AFTER}
        for k in sweep_keys:
            v = (r["sweep"] or {}).get(k)
            d[f"sweep.{k}"] = json.dumps(v) if isinstance(v, (list, dict)) else v
        for k in metric_keys:
            d[k] = (r["metrics"] or {}).get(k)
        flat.append(d)
    return cols, flat


def _csv_cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))
    return str(v)


def write_csv(rows: list[dict[str, Any]], path: str | Path) -> Path:
    """Write ``rows`` (store rows) as CSV; floats with ``repr`` (they read back exactly)."""
    cols, flat = table(rows)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for d in flat:
            w.writerow([_csv_cell(d[c]) for c in cols])
    return path


def _arrow_type(values: list[Any]):
    import pyarrow as pa

    present = [v for v in values if v is not None]
    if present and all(isinstance(v, bool) for v in present):
        return pa.bool_()
    if present and all(isinstance(v, int) and not isinstance(v, bool) for v in present):
        return pa.int64()
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present):
        return pa.float64()
    return pa.string()


def write_parquet(rows: list[dict[str, Any]], path: str | Path) -> Path:
    """Write ``rows`` (store rows) as Parquet (column types in the module docstring)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    cols, flat = table(rows)
    arrays, fields = [], []
    for c in cols:
        vals = [d[c] for d in flat]
        if c in ("seed", "ticks"):
            t = pa.int64()
        elif c in ("wall_time_s", "cpu_time_s"):
            t = pa.float64()
        elif c in _FIRST or c in _AFTER:
            t = pa.string()
        else:
            t = _arrow_type(vals)
        if t == pa.float64():
            vals = [None if v is None else float(v) for v in vals]
        elif t == pa.string():
            vals = [None if v is None else (v if isinstance(v, str) else json.dumps(v)) for v in vals]
        arrays.append(pa.array(vals, type=t))
        fields.append(pa.field(c, t))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.Table.from_arrays(arrays, schema=pa.schema(fields)), path)
    return path


def export(db: str | Path, formats: tuple[str, ...] = FORMATS, out_dir: str | Path | None = None,
           study: str | None = None) -> list[Path]:
    """Export the store ``db`` in each of ``formats`` to ``out_dir`` (default: the database's folder)."""
    from shared_control.study.store import ResultsStore

    with ResultsStore.open(db) as store:
        rows = store.rows(study)
    out = Path(out_dir) if out_dir is not None else Path(db).parent
    writers = {"csv": write_csv, "parquet": write_parquet}
    return [writers[f](rows, out / f"results.{f}") for f in formats]
