"""Rerun component columns and property values built straight from numpy, sent without the SDK's wrappers.

``Archetype.columns(...)`` validates and converts every field of the archetype through its attrs
converters, then re-partitions, and ``RecordingStream.send_columns`` checks and repacks them again;
per call that is most of a block's Python work. :func:`column` builds the same column for one field:
the archetype's own descriptor (``Archetype.descriptor_<field>()``), the arrow array the field's own
component batch class (``rerun.components.<Component>Batch``, the converter the archetype uses)
would build, made directly from numpy for the arrow types a recording uses (float64 scalars,
float32 vectors of fixed size, packed RGBA colours from uint8, 2D line strips, strings; anything
else through the batch class itself), and the row lengths. :func:`send` hands such columns with
their ``sim_time`` to the recording stream's native ``send_arrow_chunk``, which is what
``send_columns`` ends in; :func:`log_static` sends what ``log(..., static=True)`` logs as the
one-row static chunk (no time column) that Rerun's batcher would make of it, straight to the same
``send_arrow_chunk`` (the batcher's thread then has nothing to do for the static part).
The arrow data, the descriptors and so the recording are those of
``Archetype.columns(field=data).partition(lengths)`` and ``rec.send_columns`` (``tests/test_recording_parts.py``
compares them field by field, ``tests/test_recording_content.py`` whole recordings).

:func:`any_values` is ``rerun.AnyValues(**values)`` for the recording properties, with each value
converted by the rule ``AnyValues`` applies to it (a bool, a float, a string: a one-element array
of that arrow type; a list of floats or of strings: an array of them; an empty string or list
dropped unless the name was logged before in the process, its type kept in ``AnyValues``' registry),
without its trial-and-error parsing; the arrays of values seen before (most of a scenario's, trial
after trial) are kept (:data:`VALUES_KEPT`). :func:`send_property` sends them as
``rec.send_property`` does.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Hashable, Iterable
from functools import cache, lru_cache
from typing import Any

import numpy as np

#: Static log items already converted, per key (:func:`static_items`); the oldest dropped past :data:`STATIC_KEPT`.
_STATIC: OrderedDict[Hashable, list[tuple[str, dict]]] = OrderedDict()
STATIC_KEPT = 16
#: Property values already converted (:func:`any_values`), at most this many (then all are dropped).
VALUES_KEPT = 4096
_VALUES: dict[tuple, Column] = {}


class Column:
    """A component's descriptor and its arrow array (a column: one list per row, or a property's batch).

    Has the two methods the SDK reads of a component batch or column (``component_descriptor``,
    ``as_arrow_array``), so it also goes where those go (``rec.log``, ``rec.send_columns``).
    """

    __slots__ = ("descriptor", "array")

    def __init__(self, descriptor: Any, array: Any) -> None:
        self.descriptor = descriptor
        self.array = array

    def component_descriptor(self) -> Any:
        return self.descriptor

    def as_arrow_array(self) -> Any:
        return self.array


@cache
def _field(archetype: type, field: str) -> tuple[Any, type, Any]:
    import rerun as rr

    desc = getattr(archetype, f"descriptor_{field}")()
    batch = getattr(rr.components, desc.component_type.rsplit(".", 1)[1] + "Batch")
    return desc, batch, batch._ARROW_DATATYPE


@cache
def _form(arrow_type: Any) -> str:
    """Which of :func:`batch_array`'s numpy forms an arrow type takes: ``f64``, ``f32xN``, ``rgba``,
    ``strips2d``, ``str`` or ``""`` (through the batch class)."""
    import pyarrow as pa

    t = arrow_type
    if t == pa.float64():
        return "f64"
    if pa.types.is_fixed_size_list(t) and t.value_type == pa.float32():
        return "f32xN"
    if t == pa.uint32():
        return "rgba"
    if (pa.types.is_list(t) and pa.types.is_fixed_size_list(t.value_type) and t.value_type.list_size == 2
            and t.value_type.value_type == pa.float32()):
        return "strips2d"
    return "str" if t == pa.string() else ""


def batch_array(batch: type, arrow_type: Any, data: Any):
    """``batch(data).as_arrow_array()``, built from numpy when ``data`` is one of the recording's forms.

    float64 (``Scalar``): the values flattened; a fixed-size list of float32 (positions, vectors,
    quaternions, sizes): an ``(N, size)`` array; uint32 (``Color``): an ``(N, 4)`` uint8 RGBA array
    packed as ``0xRRGGBBAA``; a list of 2D points (``LineStrip2D``): a list of ``(k, 2)`` arrays;
    string: a list of str. Anything else goes through ``batch``.
    """
    import pyarrow as pa

    t, form = arrow_type, _form(arrow_type)
    if isinstance(data, np.ndarray):
        if form == "f64":
            return pa.array(np.ascontiguousarray(data, dtype=np.float64).reshape(-1))
        if form == "f32xN" and data.ndim == 2 and data.shape[1] == t.list_size:
            return pa.FixedSizeListArray.from_arrays(pa.array(np.ascontiguousarray(data, dtype=np.float32).reshape(-1)),
                                                     type=t)
        if form == "rgba" and data.dtype == np.uint8 and data.ndim == 2 and data.shape[1] == 4 and len(data) > 1:
            abgr = np.ascontiguousarray(data[:, ::-1])  # as rerun packs it: bytes a, b, g, r of a little-endian uint32
            return pa.array(abgr.view("<u4").reshape(-1).astype(np.uint32), type=t)
    elif isinstance(data, list) and data:
        if form == "strips2d" and all(isinstance(s, np.ndarray) and s.ndim == 2 and s.shape[1] == 2 for s in data):
            offsets = np.zeros(len(data) + 1, dtype=np.int32)
            np.cumsum([len(s) for s in data], out=offsets[1:])
            flat = np.concatenate(data).astype(np.float32).reshape(-1)
            inner = pa.FixedSizeListArray.from_arrays(pa.array(flat), type=t.value_type)
            return pa.ListArray.from_arrays(pa.array(offsets), inner, type=t)
        if form == "str" and all(isinstance(s, str) for s in data):
            return pa.array(data, type=t)
    return batch(data).as_arrow_array()


def column(archetype: type, field: str, data: Any, lengths: Any = None) -> Column:
    """``archetype.columns(**{field: data}).partition(lengths)``'s column of ``field``.

    ``lengths`` (rows,): how many of the batch's elements each row holds (default one each), or one
    whole number for every row alike; for ``Scalars``, whose batch is flat, give the row width.
    """
    import pyarrow as pa

    desc, batch, t = _field(archetype, field)
    values = batch_array(batch, t, data)
    if lengths is None:
        offsets = _even_offsets(len(values), 1)
    elif isinstance(lengths, (int, np.integer)):
        if lengths < 1 or len(values) % lengths:
            raise ValueError(f"{field}: {len(values)} elements are not rows of {lengths}")
        offsets = _even_offsets(len(values), int(lengths))
    else:
        off = np.zeros(len(lengths) + 1, dtype=np.int32)
        np.cumsum(lengths, out=off[1:])
        offsets = pa.array(off)
    return Column(desc, pa.ListArray.from_arrays(offsets, values))


@lru_cache(maxsize=64)
def _even_offsets(count: int, every: int):
    """The int32 list offsets ``0, every, 2 every, ..., count`` (rows of ``every`` elements), kept: a
    block's columns share their row counts and widths, and arrow arrays are immutable."""
    import pyarrow as pa

    return pa.array(np.arange(0, count + 1, every, dtype=np.int32))


def columns(archetype: type, lengths: Any = None, **fields: Any) -> list[Column]:
    """:func:`column` of each field, in the order given (keep the archetype's own field order)."""
    return [column(archetype, f, v, lengths) for f, v in fields.items()]


def timeline(times_s: np.ndarray):
    """The ``sim_time`` index column of times ``(rows,)`` [s], as ``rr.TimeColumn("sim_time", duration=times_s)``
    builds it (nanoseconds, truncated); one for the several entities sent at the same rows."""
    import pyarrow as pa

    return pa.array((np.asarray(times_s, dtype=float) * 1e9).astype("timedelta64[ns]"), pa.duration("ns"))


def send(rec, entity: str, times_s: Any, cols: Iterable[Any]) -> None:
    """``rec.send_columns(entity, indexes=[rr.TimeColumn("sim_time", duration=times_s)], columns=cols)``.

    ``times_s`` (rows,) [s], or their :func:`timeline`; every column has one row per time.
    """
    import pyarrow as pa
    import rerun_bindings

    t = times_s if isinstance(times_s, pa.Array) else timeline(times_s)
    comps = {c.component_descriptor(): c.as_arrow_array() for c in cols}  # Columns, or the SDK's ComponentColumns
    for d, a in comps.items():
        if len(a) != len(t):
            raise ValueError(f"{entity}: column {d} has {len(a)} rows for {len(t)} times")
    rerun_bindings.send_arrow_chunk(entity, timelines={"sim_time": t}, components=comps, recording=rec.to_native())


def batches_of(entity: Any) -> list:
    """The component batches ``rerun.log`` takes from what it is given (an archetype, or batches)."""
    as_batches = getattr(entity, "as_component_batches", None)
    return list(as_batches()) if as_batches is not None else list(entity)


def components_of(batches: Iterable[Any]) -> dict:
    """``{descriptor: arrow array}`` of component batches as ``rerun.log`` collects them (the first of a
    descriptor given twice, none without an array)."""
    out: dict = {}
    for b in batches:
        d, a = b.component_descriptor(), b.as_arrow_array()
        if a is not None and d not in out:
            out[d] = a
    return out


def one_row(components: dict) -> dict:
    """``{descriptor: one-row list array}`` of ``{descriptor: arrow array}``: each batch as the single
    row of a static chunk's column, as the batcher builds it from a static log call."""
    import pyarrow as pa

    return {d: pa.ListArray.from_arrays(_one_row_offsets(len(a)), a) for d, a in components.items()}


@lru_cache(maxsize=64)
def _one_row_offsets(count: int):
    """The int32 list offsets ``[0, count]`` of one row of ``count`` elements, kept (most are one)."""
    import pyarrow as pa

    return pa.array([0, count], pa.int32())


def log_static(rec, entity: str, rows: dict) -> None:
    """``rec.log(entity, batches, static=True)`` of the ``{descriptor: one-row list array}`` :func:`static_items`
    keeps: the static chunk (no time column) Rerun's batcher would build of it, sent directly."""
    import rerun_bindings

    rerun_bindings.send_arrow_chunk(entity, timelines={}, components=rows, recording=rec.to_native())


def take(a: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """``a[rows]`` (a copy), by a strided slice when ``rows`` are evenly spaced and increasing.

    The trial's signals are fields of one structured row array, so each is a strided view; indexing
    such a view with an index array takes numpy's slow general path, a slice does not.
    """
    sl = _even_slice(rows)
    return a[rows] if sl is None else a[sl].copy()


def _even_slice(rows: np.ndarray) -> slice | None:
    """The slice ``rows`` spell when they are evenly spaced and increasing (and not empty), else None."""
    n = len(rows)
    if n == 0:
        return None
    step = int(rows[1] - rows[0]) if n > 1 else 1
    if step > 0 and (n < 3 or bool((np.diff(rows) == step).all())):
        return slice(int(rows[0]), int(rows[-1]) + 1, step)
    return None


def static_items(key: Hashable, build: Callable[[], list[tuple[str, Any]]]) -> list[tuple[str, dict]]:
    """``[(entity, {descriptor: one-row list array}), ...]`` (:func:`one_row`) of ``build()``'s
    ``[(entity, archetype or component batches), ...]``, built once per key.

    For the static part of a recording, the same for every trial of a scene: ``key`` must name
    everything ``build`` reads. :func:`log_static` of an item logs what
    ``rec.log(entity, archetype, static=True)`` would.
    """
    items = _STATIC.get(key)
    if items is None:
        items = [(entity, one_row(components_of(batches_of(arch)))) for entity, arch in build()]
        _STATIC[key] = items
        while len(_STATIC) > STATIC_KEPT:
            _STATIC.popitem(last=False)
    else:
        _STATIC.move_to_end(key)
    return items


_DROP = object()


def _value_key(k: str, v: Any) -> tuple | None:
    """The key of a non-empty property value in :data:`_VALUES` (floats by their bits: ``-0.0`` is not ``0.0``)."""
    if isinstance(v, bool):
        return (k, "b", v)
    if isinstance(v, float):
        return (k, "f", v.hex())
    if isinstance(v, str):
        return (k, "s", v) if v else None
    if isinstance(v, list) and v:
        if all(isinstance(x, float) for x in v):
            return (k, "fl", tuple(x.hex() for x in v))
        if all(isinstance(x, str) for x in v):
            return (k, "sl", tuple(v))
    return None


def _arrow(v: Any, cached: Any):
    import pyarrow as pa

    if isinstance(v, (str, list)) and not v and cached is None:
        return _DROP  # dropped, as AnyValues drops an empty value of a name not logged before in the process
    if isinstance(v, list) and not v:
        return pa.array([], cached)
    if isinstance(v, bool):
        return pa.array([v], pa.bool_())
    if isinstance(v, float):
        return pa.array([v], pa.float64())
    if isinstance(v, str):
        return pa.array([v], pa.string())
    if isinstance(v, list) and v and all(isinstance(x, float) for x in v):
        return pa.array(v, pa.float64())
    if isinstance(v, list) and v and all(isinstance(x, str) for x in v):
        return pa.array(v, pa.string())
    return None


def any_values(values: dict[str, Any]) -> list:
    """The component batches of ``rerun.AnyValues(**values)`` (module docstring), for ``send_property``.

    The values are those :func:`~shared_control.recording.recorder._num` leaves (bools, floats,
    strings, lists of floats or of strings); with anything else, all go through ``rerun.AnyValues``.
    """
    import rerun as rr
    from rerun import ComponentDescriptor
    from rerun.any_batch_value import ANY_VALUE_TYPE_REGISTRY, ArrowTypeOnly

    out, new, keep = [], [], []
    for k, v in values.items():
        key = _value_key(k, v)
        hit = None if key is None else _VALUES.get(key)
        if hit is not None:  # converted before: its name's type is registered, and it is its own
            out.append(hit)
            continue
        d = ComponentDescriptor(k)
        entry = ANY_VALUE_TYPE_REGISTRY.get(d)
        cached = None if entry is None else entry.pa_type
        a = _arrow(v, cached)
        if a is None or (cached is not None and a is not _DROP and a.type != cached):
            return rr.AnyValues(**values).as_component_batches()
        if a is _DROP:
            continue
        if cached is None:
            new.append((d, a.type))
        c = Column(d, a)
        out.append(c)
        if key is not None:
            keep.append((key, c))
    for d, t in new:  # as AnyValues does: a name keeps its first type in this process
        ANY_VALUE_TYPE_REGISTRY.register(d, ArrowTypeOnly(t))
    if len(_VALUES) + len(keep) > VALUES_KEPT:
        _VALUES.clear()
    _VALUES.update(keep)
    return out


def send_property(rec, name: str, batches: Iterable[Any] | dict) -> None:
    """``rec.send_property(name, batches)`` (static, under ``/__properties/<name>``) as :func:`log_static`
    sends a static log; ``batches`` may be their one-row columns already (:func:`static_items`)."""
    import rerun_bindings

    log_static(rec, rerun_bindings.new_property_entity_path([name]),
               batches if isinstance(batches, dict) else one_row(components_of(batches)))
