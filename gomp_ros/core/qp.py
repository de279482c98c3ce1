"""QP backends behind one small interface, so solvers can be measured side by side.

Problem form (fixed sparsity, values updated in place between SQP iterations):
    minimize 1/2 x'Px + c'x  s.t.  A x = b,  g_l <= G x <= g_u,  x_l <= x <= x_u.
Matrices are given as COO triplets in a fixed order; ``Pattern`` maps that order to CSC so an update
is a gather, never a new factorization pattern (a dense->CSC conversion would drop explicit zeros).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import scipy.sparse as sp

from gomp_ros.core.qp_kernels import stacked_pattern

INF = 1e20


class Pattern:
    """CSC structure of a COO pattern (rows, cols) with no duplicates; ``csc(data)`` builds the matrix."""

    def __init__(self, rows: np.ndarray, cols: np.ndarray, shape: tuple[int, int]) -> None:
        rows = np.asarray(rows, dtype=np.int64)
        cols = np.asarray(cols, dtype=np.int64)
        if len(rows) and (rows.min() < 0 or rows.max() >= shape[0] or cols.min() < 0 or cols.max() >= shape[1]):
            raise ValueError(f"a QP pattern entry is outside its shape {shape}")
        # CSC order: by column, then row; perm[k] is the COO entry at CSC position k
        self.perm = np.lexsort((rows, cols))
        r, c = rows[self.perm], cols[self.perm]
        if np.any((r[1:] == r[:-1]) & (c[1:] == c[:-1])):
            raise ValueError("duplicate entries in a QP pattern")
        self.indices = r.astype(np.int32)
        self.indptr = np.concatenate([[0], np.cumsum(np.bincount(c, minlength=shape[1]))]).astype(np.int32)
        self.shape = shape

    @classmethod
    def stacked(cls, fixed: Pattern, stages: np.ndarray, width: int, stage_cols: int) -> Pattern:
        """``fixed`` with rows appended below it, row i over the ``width`` columns from stages[i] * stage_cols
        (stages non-decreasing: each a stage's variables), their COO entries after fixed's, row by row: the same
        structure as the pattern of all those entries, without its sort (``qp_kernels.stacked_pattern``)."""
        stages = np.ascontiguousarray(stages, dtype=np.int64)
        k = len(stages)
        if k and (np.any(np.diff(stages) < 0) or stages[0] < 0 or stages[-1] * stage_cols + width > fixed.shape[1]):
            raise ValueError("appended rows must come stage by stage, inside the pattern's columns")
        nnz = len(fixed.perm) + k * width
        out = cls.__new__(cls)
        out.perm = np.empty(nnz, dtype=np.int64)
        out.indices = np.empty(nnz, dtype=np.int32)
        out.indptr = np.empty(fixed.shape[1] + 1, dtype=np.int32)
        stacked_pattern(fixed.indptr, fixed.indices, np.ascontiguousarray(fixed.perm, dtype=np.int64), fixed.shape[0],
                        stages, width, stage_cols, out.perm, out.indices, out.indptr)
        out.shape = (fixed.shape[0] + k, fixed.shape[1])
        return out

    def csc(self, data: np.ndarray) -> sp.csc_matrix:
        return sp.csc_matrix((data[self.perm], self.indices.copy(), self.indptr.copy()), shape=self.shape)

    def values(self, data: np.ndarray) -> np.ndarray:
        return data[self.perm]


@dataclass
class QPData:
    """One QP; eq/ineq matrices as data arrays over their fixed patterns."""

    p: sp.csc_matrix  # (N, N), upper triangle is enough
    c: np.ndarray  # (N,)
    eq: Pattern
    eq_data: np.ndarray
    b: np.ndarray
    ineq: Pattern
    ineq_data: np.ndarray
    g_l: np.ndarray
    g_u: np.ndarray
    x_l: np.ndarray
    x_u: np.ndarray
    p_upper: bool = False  # p holds only its upper triangle already (sorted CSC)

    def objective_upper(self) -> sp.csc_matrix:
        """P's upper triangle, as the solvers take it."""
        return self.p if self.p_upper else sp.triu(self.p, format="csc")


@dataclass(frozen=True)
class QPSolution:
    """status: 'solved', 'infeasible', 'max_iter' or 'failed'."""

    status: str
    x: np.ndarray | None
    iterations: int
    solve_time: float  # s

    @property
    def solved(self) -> bool:
        return self.status == "solved"


class QPSolver(Protocol):
    """``setup`` once per pattern; ``update`` refreshes the constraint matrices and bounds only (P and c
    are fixed after setup: the SQP's objective does not change between iterations)."""

    def setup(self, qp: QPData) -> None: ...

    def update(self, qp: QPData) -> None: ...

    def solve(self, x0: np.ndarray | None = None) -> QPSolution: ...


class OSQPSolver:
    """OSQP (ADMM). Rows stacked as [A; G; I]; counts success only on 'solved' (polishing is off)."""

    def __init__(self, eps: float = 1e-4, rho: float = 0.01, max_iter: int = 6000) -> None:
        self.settings = dict(eps_abs=eps, eps_rel=eps, rho=rho, max_iter=max_iter, polishing=False,
                             verbose=False, warm_starting=True, eps_prim_inf=1e-5, eps_dual_inf=1e-5)
        self._solver = None
        self._y: np.ndarray | None = None

    def _stack(self, qp: QPData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        data = np.concatenate([qp.eq_data, qp.ineq_data, np.ones(len(qp.x_l))])
        lo = np.concatenate([qp.b, qp.g_l, qp.x_l])
        hi = np.concatenate([qp.b, qp.g_u, qp.x_u])
        return data, np.maximum(lo, -INF), np.minimum(hi, INF)

    def setup(self, qp: QPData) -> None:
        import osqp

        n = qp.p.shape[0]
        ne, ni = qp.eq.shape[0], qp.ineq.shape[0]
        eq_r, eq_c = _coo(qp.eq)
        in_r, in_c = _coo(qp.ineq)
        rows = np.concatenate([eq_r, in_r + ne, np.arange(n) + ne + ni])
        cols = np.concatenate([eq_c, in_c, np.arange(n)])
        self._pattern = Pattern(rows, cols, (ne + ni + n, n))
        data, lo, hi = self._stack(qp)
        self._solver = osqp.OSQP()
        self._solver.setup(qp.objective_upper(), qp.c, self._pattern.csc(data), lo, hi,
                           **self.settings)
        self._y = None

    def update(self, qp: QPData) -> None:
        data, lo, hi = self._stack(qp)
        self._solver.update(Ax=self._pattern.values(data), l=lo, u=hi)

    def solve(self, x0: np.ndarray | None = None) -> QPSolution:
        import osqp

        if x0 is not None:
            if self._y is not None:
                self._solver.warm_start(x=x0, y=self._y)
            else:
                self._solver.warm_start(x=x0)
        t0 = time.perf_counter()
        res = self._solver.solve(raise_error=False)
        dt = time.perf_counter() - t0
        st = res.info.status_val
        s = osqp.SolverStatus
        if st == s.OSQP_SOLVED:
            self._y = res.y
            return QPSolution("solved", res.x, res.info.iter, dt)
        if st in (s.OSQP_PRIMAL_INFEASIBLE, s.OSQP_PRIMAL_INFEASIBLE_INACCURATE):
            return QPSolution("infeasible", None, res.info.iter, dt)
        if st == s.OSQP_MAX_ITER_REACHED:
            return QPSolution("max_iter", None, res.info.iter, dt)
        return QPSolution("failed", None, res.info.iter, dt)


PIQP_PRECONDITIONER_ITER = 1
#: PIQP's KKT backend. GOMP's QPs (variables stage by stage, every row within one or two stages) have a
#: block-tridiagonal KKT system, which the multistage backend factors ~25 % faster than the general sparse
#: LDL' with the rows condensed in ('sparse_ldlt_cond', measured on 119 of the planner's own QPs: 2.1 against
#: 2.7-3.0 ms a solve, the same iterations). On QPs without that structure it is much slower: use 'sparse_ldlt_cond'.
PIQP_KKT = "sparse_multistage"
#: GOMP's QPs that PIQP solves or proves infeasible take fewer than 50 iterations (the scene suite's 135
#: candidates alone: solved median 15, at most 21; infeasible median 17, at most 42); one still going at 60 is
#: one it cannot decide, and 200 iterations of it cost ~60 ms for the same answer ('max_iter': the SQP steps
#: back with half the trust region, as from a QP that failed)
PIQP_MAX_ITER = 60
#: the duality gap PIQP stops at (absolute and relative). Its own default (1e-8, 1e-9) held GOMP's QPs one or two
#: interior-point iterations past where their residuals were within ``eps`` (86 QPs of a request: 15 -> 13 median,
#: 14 % less solver time, the same statuses, the solutions within 5e-4 of the default's); a feasible step is the
#: SQP's nonlinear check's to decide anyway
PIQP_GAP = 1e-6


class PIQPSolver:
    """PIQP (proximal interior point, sparse). Equalities, inequalities and bounds kept apart."""

    def __init__(self, eps: float = 1e-5, max_iter: int = PIQP_MAX_ITER, kkt: str | None = None,
                 gap: float = PIQP_GAP) -> None:
        self.eps = eps
        self.gap = gap
        self.max_iter = max_iter
        self.kkt = kkt or PIQP_KKT
        self._solver = None

    def setup(self, qp: QPData) -> None:
        import piqp

        self._solver = piqp.SparseSolver()
        st = self._solver.settings
        st.eps_abs = self.eps
        st.eps_rel = self.eps
        st.eps_duality_gap_abs = self.gap
        st.eps_duality_gap_rel = self.gap
        st.max_iter = self.max_iter
        st.verbose = False
        # GOMP's rows are already scaled to O(1) (limits, metres): one equilibration pass is enough
        st.preconditioner_iter = PIQP_PRECONDITIONER_ITER
        st.kkt_solver = getattr(piqp.KKTSolver, self.kkt)
        self._solver.setup(qp.objective_upper(), qp.c, qp.eq.csc(qp.eq_data), qp.b,
                           qp.ineq.csc(qp.ineq_data), _clip(qp.g_l), _clip(qp.g_u), _clip(qp.x_l),
                           _clip(qp.x_u))

    def update(self, qp: QPData) -> None:
        self._solver.update(A=qp.eq.csc(qp.eq_data), b=qp.b, G=qp.ineq.csc(qp.ineq_data), h_l=_clip(qp.g_l),
                            h_u=_clip(qp.g_u), x_l=_clip(qp.x_l), x_u=_clip(qp.x_u))

    def solve(self, x0: np.ndarray | None = None) -> QPSolution:
        import piqp

        t0 = time.perf_counter()
        status = self._solver.solve()
        dt = time.perf_counter() - t0
        res = self._solver.result
        it = int(res.info.iter)
        if status == piqp.PIQP_SOLVED:
            return QPSolution("solved", np.array(res.x), it, dt)
        if status in (piqp.PIQP_PRIMAL_INFEASIBLE, piqp.PIQP_DUAL_INFEASIBLE):
            return QPSolution("infeasible", None, it, dt)
        if status == piqp.PIQP_MAX_ITER_REACHED:
            return QPSolution("max_iter", None, it, dt)
        return QPSolution("failed", None, it, dt)


def _clip(a: np.ndarray) -> np.ndarray:
    """PIQP wants true infinities for absent bounds."""
    return np.where(a >= INF, np.inf, np.where(a <= -INF, -np.inf, a))


def _coo(p: Pattern) -> tuple[np.ndarray, np.ndarray]:
    """Rows and columns of a pattern in its original (COO) order."""
    cols_sorted = np.repeat(np.arange(p.shape[1]), np.diff(p.indptr))
    rows = np.empty(len(p.perm), dtype=np.int64)
    cols = np.empty(len(p.perm), dtype=np.int64)
    rows[p.perm] = p.indices
    cols[p.perm] = cols_sorted
    return rows, cols


SOLVERS = {"osqp": OSQPSolver, "piqp": PIQPSolver}


def make_solver(name: str) -> QPSolver:
    """A new solver instance by name ('osqp' or 'piqp')."""
    try:
        return SOLVERS[name]()
    except KeyError:
        raise ValueError(f"unknown QP solver {name!r}; choose from {', '.join(SOLVERS)}") from None
