"""A block's per-tick state as one named record (a numpy structured array of one element).

Each block of the haptic loop (a master, a channel direction, a passivity port, the mapping, the
guidance fixture) owns one record of its dtype; its Python class reads and writes the record by field
name and passes ``rec`` (a ``numpy.void`` viewing it) to its compiled step. A compiled loop that
steps several blocks in one call keeps their records as fields of its own record: it asks each block
to :meth:`RecordBlock.bind` to its field, after which the block's methods and the loop's compiled tick
work on the same numbers. Nothing else rebinds or reads a block's fields by offset.
"""

from __future__ import annotations

import numpy as np

from shared_control.errors import InputError


class RecordBlock:
    """Mixin: ``state`` (1,) of the class's ``DTYPE`` and ``rec`` = ``state[0]``."""

    DTYPE: np.dtype

    def _new_record(self) -> None:
        self.state = np.zeros(1, dtype=self.DTYPE)
        self.rec = self.state[0]

    def bind(self, view: np.ndarray) -> None:
        """Move the record into ``view`` (shape (1,), this block's dtype; e.g. a loop record's field)
        and keep working there: the current values are copied in."""
        if not (isinstance(view, np.ndarray) and view.dtype == self.DTYPE and view.shape == (1,)):
            raise InputError(f"{type(self).__name__}.bind: expected a (1,) array of the block's record dtype, got "
                             f"{getattr(view, 'dtype', type(view).__name__)} {getattr(view, 'shape', '')}")
        view[...] = self.state
        self.state = view
        self.rec = view[0]
