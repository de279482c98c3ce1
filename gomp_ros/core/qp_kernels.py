"""Compiled loops of the QP layer (numba): the CSC structure of a QP's inequality rows, its fixed rows with the
rows of one linearization appended (``qp.Pattern.stacked``), built column by column without a sort.

Compiled on first use and cached next to this module (numba's ``cache=True``; set ``NUMBA_CACHE_DIR`` where the
installation is read-only).
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def stacked_pattern(f_indptr: np.ndarray, f_indices: np.ndarray, f_perm: np.ndarray, n_rows: int, stages: np.ndarray,
                    width: int, stage_cols: int, perm_out: np.ndarray, indices_out: np.ndarray,
                    indptr_out: np.ndarray) -> None:
    """The CSC structure of a fixed pattern (f_indptr, f_indices, f_perm: its ``Pattern`` arrays, ``n_rows`` rows, one
    COO entry per CSC entry) with rows appended below it: appended row i spans the ``width`` columns from
    stages[i] * stage_cols (stages non-decreasing), its COO entries after the fixed ones, row by row. Writes perm_out
    (the COO entry at each CSC position), indices_out (its row) and indptr_out (per column), as ``Pattern`` has them:
    in each column the fixed rows (all above the appended ones), then the appended rows in order."""
    n_cols = f_indptr.shape[0] - 1
    n_stages = n_cols // stage_cols + 1
    first = np.zeros(n_stages + 1, dtype=np.int64)  # appended rows of stage s: first[s]:first[s + 1]
    for i in range(stages.shape[0]):
        first[stages[i] + 1] += 1
    for s in range(n_stages):
        first[s + 1] += first[s]
    n_fixed = f_perm.shape[0]
    pos = 0
    indptr_out[0] = 0
    for c in range(n_cols):
        for e in range(f_indptr[c], f_indptr[c + 1]):
            perm_out[pos] = f_perm[e]
            indices_out[pos] = f_indices[e]
            pos += 1
        s, j = c // stage_cols, c % stage_cols
        if j < width:
            for i in range(first[s], first[s + 1]):
                perm_out[pos] = n_fixed + i * width + j
                indices_out[pos] = n_rows + i
                pos += 1
        indptr_out[c + 1] = pos
