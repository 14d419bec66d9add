"""The world loop's state moved into two flat arrays, so its compiled tick unboxes two arrays.

Numba unboxes every array argument on each call (about 0.25 us apiece on this machine), so the 28
arguments of :func:`~shared_control.teleop._kernels.remote6_between` cost about 10 us a tick, more
than all of its arithmetic. :func:`pack6` copies the arrays of a :class:`RemoteLoop`'s master,
mapping, energy ports and both channel directions into one float64 and one int64 arena (the order
of the ``R_*`` offsets of :mod:`shared_control.teleop._kernels`) and rebinds each object's attribute
to its view into the arena: the values are the same, the objects' own methods keep working on them
(they all update their arrays in place), and the compiled ticks (``remote6_world_tick``,
``remote1_world_in`` and ``remote1_world_out``) find them through the offsets in the int arena's header.
"""

from __future__ import annotations

import numpy as np

from shared_control.teleop import _kernels as K


def pack(loop) -> tuple[np.ndarray, np.ndarray]:
    """Move ``loop``'s per-tick arrays into arenas ``(Fa, Ia)``; attributes are rebound to views.

    A 1-DoF loop (joystick, :class:`~shared_control.teleop.mapping.Mapping1`) has no master or mapping
    vectors: their slots are empty.
    """
    m, bwd, fwd = loop.master, loop.bwd, loop.fwd
    six = not loop.one_dof
    floats = [  # (owner, attribute) in the order of the R_* offsets
        (loop, "_io"), (loop, "_bwd_buf"), (bwd, "_vals"), (bwd, "_F"), (bwd, "_u"), (bwd, "_held"),
        (m, "_S") if six else None, (m, "_C") if six else None, (m, "_H") if six else None,
        (loop.mapping, "A") if six else None, (loop.port_m, "E"), (loop.port_s, "E"),
        (loop, "f_feedback"), (loop, "_x_last"), (loop, "_fwd_buf"), (fwd, "_vals"), (fwd, "_F"), (fwd, "_u"),
        (fwd, "_held"), (loop, "_T_set"),
    ]
    ints = [(bwd, "_sent"), (bwd, "_I"), (fwd, "_sent"), (fwd, "_I")]
    return pack_arrays(floats, ints, K.R_HEADER)


def pack_arrays(floats: list, ints: list, header: int) -> tuple[np.ndarray, np.ndarray]:
    """Copy arrays into a float64 arena ``Fa`` and an int64 arena ``Ia``, rebinding each owner's attribute.

    ``floats`` and ``ints`` list ``(owner, attribute)`` pairs (the attribute a float64, resp. int64,
    array, rebound to its view into the arena, same shape and values), ``None`` for an empty slot, or
    an int ``n`` for ``n`` elements the caller binds itself. ``Ia[r]`` is the offset of float slot ``r``
    in ``Fa``, ``Ia[len(floats) + r]`` that of int slot ``r`` in ``Ia``; the int slots start at ``header``.
    """
    if len(floats) + len(ints) > header:
        raise ValueError(f"header: {header} slots cannot hold {len(floats)} + {len(ints)} offsets")

    def size(item):
        return 0 if item is None else item if isinstance(item, int) else getattr(*item).size

    Fa = np.zeros(sum(size(it) for it in floats))
    Ia = np.zeros(header + sum(size(it) for it in ints), dtype=np.int64)
    for arena, items, base, pos in ((Fa, floats, 0, 0), (Ia, ints, len(floats), header)):
        for r, item in enumerate(items):
            Ia[base + r] = pos
            if item is None or isinstance(item, int):
                pos += size(item)
                continue
            owner, attr = item
            old = getattr(owner, attr)
            if old.dtype != arena.dtype:
                raise TypeError(f"{type(owner).__name__}.{attr}: a {old.dtype} array cannot live in a {arena.dtype} arena")
            view = arena[pos:pos + old.size].reshape(old.shape)
            view[...] = old
            setattr(owner, attr, view)
            pos += old.size
    return Fa, Ia
