"""A controller's arrays as views of one float64 buffer, so its compiled step takes one array.

Each array a compiled call takes from Python costs its unboxing (numba's wrapper allocates and
frees a record of it per argument, ~600 instructions): DTSMNAC's fifteen arrays and its
governor's eight were a tenth of the bridge's cycle. An `Arena` lays its parts out in one
buffer whose head is the layout (per part: offset, rows, columns, as floats: exact for these
sizes); the kernel takes the buffer and cuts its parts out itself (`part`, `part2`: views,
nothing is allocated or copied).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from numeric.jit import kernel

_HEAD = 3   # layout floats per part: offset, rows, columns


class Arena:
    """Parts of the given shapes (1-D or 2-D), zeroed, as views of `buffer`."""

    def __init__(self, shapes: Sequence[tuple[int, ...]]) -> None:
        dims = [(s[0], 1) if len(s) == 1 else (s[0], s[1]) for s in shapes]
        offset = _HEAD * len(dims)
        self.buffer = np.zeros(offset + sum(r * c for r, c in dims))
        self.parts: list[np.ndarray] = []
        for i, (shape, (rows, cols)) in enumerate(zip(shapes, dims, strict=True)):
            self.buffer[_HEAD * i : _HEAD * i + _HEAD] = offset, rows, cols
            view = self.buffer[offset : offset + rows * cols]
            self.parts.append(view if len(shape) == 1 else view.reshape(rows, cols))
            offset += rows * cols


@kernel()
def part(arena: np.ndarray, i: int) -> np.ndarray:
    """Part i of an Arena's buffer, 1-D."""
    start = int(arena[_HEAD * i])
    return arena[start : start + int(arena[_HEAD * i + 1]) * int(arena[_HEAD * i + 2])]


@kernel()
def part2(arena: np.ndarray, i: int) -> np.ndarray:
    """Part i of an Arena's buffer, 2-D (rows × columns)."""
    start, rows, cols = int(arena[_HEAD * i]), int(arena[_HEAD * i + 1]), int(arena[_HEAD * i + 2])
    return arena[start : start + rows * cols].reshape((rows, cols))
