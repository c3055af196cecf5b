"""Pickling the info pickle so that the MapTR code base's numpy 1.x loads it, fast.

numpy 2 reduces an array to `numpy._core.multiarray._reconstruct`, a module numpy < 2 lacks
(the MapTR code base runs numpy 1.x). We reduce every array to `numpy.ndarray(shape, dtype,
buffer)` on a `bytearray` instead: numpy 1.x and 2 both load that, the loaded array is
writeable (the baseline's dataset edits `can_bus` in place), and with protocol 5 (Python 3.8+,
the MapTR code base's) the bytearray is written as one opcode: ~2 us per array against numpy's
own ~3.5 us, which matters at ~60 arrays per sample.
"""

from __future__ import annotations

import pickle
import sys
from typing import Any, BinaryIO

import numpy as np

# Protocol 5: Python 3.8+; bytearrays in-band as one opcode.
PICKLE_PROTOCOL = 5


def _reduce_array(array: np.ndarray) -> tuple[Any, ...]:
    """`numpy.ndarray(shape, dtype, bytearray)`; the dtype string interned, so pickled once."""
    contiguous = array if array.flags.c_contiguous else np.ascontiguousarray(array)
    return np.ndarray, (contiguous.shape, sys.intern(contiguous.dtype.str), bytearray(contiguous))


def dump_portable(obj: Any, file: BinaryIO) -> None:
    """pickle.dump of `obj` with its numpy arrays reduced by `_reduce_array`."""
    pickler = pickle.Pickler(file, protocol=PICKLE_PROTOCOL)
    pickler.dispatch_table = {np.ndarray: _reduce_array}
    pickler.dump(obj)
