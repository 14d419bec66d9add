"""Reading a recording back (``rerun.chunk.RrdReader``): entities, their rows and times, the properties.

Works on complete files and on files cut short (a killed trial: no footer; read eagerly through
``RrdReader.stream()``). Used by the tests, :mod:`~shared_control.recording.merge` and anyone who
wants a recording's numbers without the viewer.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shared_control.errors import InputError

PROPERTIES = "/__properties"


def open_reader(path: str | Path):
    """``rerun.chunk.RrdReader`` of ``path`` (its warning about a missing footer silenced: the file is still read)."""
    from rerun.chunk import RrdReader

    p = Path(path)
    if not p.is_file():
        raise InputError(f"{path}: recording not found")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            return RrdReader(p)
        except Exception as exc:
            raise InputError(f"{path}: not a readable .rrd file ({type(exc).__name__}: {exc})") from None


def chunks(path: str | Path) -> list:
    """All chunks of the file's (first) recording store, in file order."""
    r = open_reader(path)
    if not r.recordings():
        raise InputError(f"{path}: no recording in the file")
    return r.stream().to_chunks()


@dataclass
class Recording:
    """A recording's contents: ``rows[entity]`` (temporal row count), ``times[entity]`` (sim_time [s],
    sorted), ``columns[entity][component]`` (one Python value per row, in time order),
    ``static[entity][component]`` (static data), ``properties[name][field]``."""

    application_id: str
    recording_id: str
    rows: dict[str, int] = field(default_factory=dict)
    times: dict[str, np.ndarray] = field(default_factory=dict)
    columns: dict[str, dict[str, list]] = field(default_factory=dict)
    properties: dict[str, dict[str, Any]] = field(default_factory=dict)
    static: dict[str, dict[str, Any]] = field(default_factory=dict)

    def metrics(self) -> dict[str, Any]:
        """The logged metrics as the trial's JSON has them (``None`` for the names in ``metrics_undefined``)."""
        out = dict(self.properties.get("metrics", {}))
        names = self.properties.get("metrics_undefined", {}).get("names", [])
        for name in [names] if isinstance(names, str) else names:
            if name:
                out[name] = None
        return out


def _unwrap(v: Any) -> Any:
    return v[0] if isinstance(v, list) and len(v) == 1 else v


def load(path: str | Path) -> Recording:
    """Everything in ``path`` (module docstring); properties with one value per field are unwrapped."""
    r = open_reader(path)
    stores = r.recordings()
    if not stores:
        raise InputError(f"{path}: no recording in the file")
    out = Recording(stores[0].application_id, stores[0].recording_id)
    for ch in r.stream().to_chunks():
        e = ch.entity_path
        rb = ch.to_record_batch()
        data = {name: rb.column(name).to_pylist() for name in rb.column_names
                if name != "rerun.controls.RowId" and name not in ch.timeline_names}
        if e.startswith(PROPERTIES + "/"):
            out.properties.setdefault(e[len(PROPERTIES) + 1:], {}).update({k: _unwrap(v[-1]) for k, v in data.items()})
            continue
        if ch.is_static:
            out.static.setdefault(e, {}).update({k: v[-1] for k, v in data.items()})
            continue
        out.rows[e] = out.rows.get(e, 0) + ch.num_rows
        cols = out.columns.setdefault(e, {})
        for k, v in data.items():
            cols.setdefault(k, []).extend(v)
        if "sim_time" in ch.timeline_names:
            t = np.asarray(rb.column("sim_time").cast("int64").to_numpy(), dtype=float) * 1e-9
            out.times[e] = np.concatenate([out.times.get(e, np.zeros(0)), t])
    for e in list(out.times):
        order = np.argsort(out.times[e], kind="stable")
        out.times[e] = out.times[e][order]
        for k, v in out.columns.get(e, {}).items():
            if len(v) == len(order):
                out.columns[e][k] = [v[i] for i in order]
    return out
