"""QP backends (gomp_ros.core.qp): the fixed-pattern matrices and both solvers on QPs with known answers."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from gomp_ros.core.qp import INF, OSQPSolver, Pattern, PIQPSolver, QPData, QPSolution, make_solver

Y = np.array([0.8, 0.6, 1.7])  # the point projected
SOLVERS = {"osqp": OSQPSolver, "piqp": PIQPSolver}
# OSQP stops at eps 1e-4 (ADMM); PIQP (interior point) at a relative duality gap of PIQP_GAP, which leaves a
# coordinate a few 1e-3 from the optimum where the objective is flat enough (its bounds and rows it holds to eps)
TOL = {"osqp": 2e-3, "piqp": 3e-3}


def projection_qp() -> QPData:
    """minimize 1/2 |x - Y|^2  s.t.  x1 + x2 = 1,  x1 - x2 + 0 x3 <= 10 (inactive),  0 <= x <= 1.

    Answer: the equality moves x1, x2 down by (0.8 + 0.6 - 1) / 2 = 0.2 each; x3 is clipped to 1.
    The inequality row stores x3's coefficient as an explicit zero so it can be set later.
    """
    eq = Pattern(np.array([0, 0]), np.array([0, 1]), (1, 3))
    ineq = Pattern(np.array([0, 0, 0]), np.array([2, 0, 1]), (1, 3))
    return QPData(p=sp.identity(3, format="csc"), c=-Y, eq=eq, eq_data=np.array([1.0, 1.0]), b=np.array([1.0]),
                  ineq=ineq, ineq_data=np.array([0.0, 1.0, -1.0]), g_l=np.array([-INF]), g_u=np.array([10.0]),
                  x_l=np.zeros(3), x_u=np.ones(3))


def solve(name: str, qp: QPData) -> QPSolution:
    solver = make_solver(name)
    solver.setup(qp)
    return solver.solve()


# --- Pattern -----------------------------------------------------------------------------------------------


def test_pattern_builds_the_scipy_matrix_and_keeps_explicit_zeros() -> None:
    rng = np.random.default_rng(2)
    shape = (7, 5)
    cells = rng.permutation(shape[0] * shape[1])[:15]
    rows, cols = cells // shape[1], cells % shape[1]
    data = rng.normal(size=15)
    data[[2, 9]] = 0.0  # explicit zeros
    pat = Pattern(rows, cols, shape)
    m = pat.csc(data)
    ref = sp.coo_matrix((data, (rows, cols)), shape=shape).toarray()
    assert m.shape == shape
    np.testing.assert_array_equal(m.toarray(), ref)
    assert m.nnz == 15  # the zeros are stored
    # stored in CSC order: column by column, rows ascending within a column
    order = np.lexsort((rows, cols))
    np.testing.assert_array_equal(m.data, data[order])
    np.testing.assert_array_equal(pat.values(data), m.data)
    np.testing.assert_array_equal(m.indices, rows[order])
    # the same pattern with other values: same structure, new values
    m2 = pat.csc(data + 1.0)
    np.testing.assert_array_equal(m2.indptr, m.indptr)
    np.testing.assert_array_equal(m2.toarray(), sp.coo_matrix((data + 1.0, (rows, cols)), shape=shape).toarray())


def test_a_stacked_pattern_is_the_pattern_of_all_its_entries() -> None:
    # a fixed pattern (entries in no particular order) with rows appended stage by stage, each over its stage's
    # first ``width`` columns (as a QP's obstacle rows over their waypoint's q): the structure the general
    # constructor sorts its way to, and the same matrix
    rng = np.random.default_rng(3)
    width, stage_cols, stages = 3, 5, 6
    shape = (9, stage_cols * stages)
    cells = rng.permutation(shape[0] * shape[1])[:25]
    f_rows, f_cols = cells // shape[1], cells % shape[1]
    fixed = Pattern(f_rows, f_cols, shape)
    for trial in range(20):
        at = np.sort(rng.integers(0, stages, size=int(rng.integers(0, 12))))
        rows = np.concatenate([f_rows, shape[0] + np.repeat(np.arange(len(at)), width)])
        cols = np.concatenate([f_cols, (at[:, None] * stage_cols + np.arange(width)).ravel()])
        whole = Pattern(rows, cols, (shape[0] + len(at), shape[1]))
        stacked = Pattern.stacked(fixed, at, width, stage_cols)
        assert stacked.shape == whole.shape
        for name in ("perm", "indices", "indptr"):
            np.testing.assert_array_equal(getattr(stacked, name), getattr(whole, name),
                                          err_msg=f"{name}, trial {trial}")
        data = rng.normal(size=len(rows))
        np.testing.assert_array_equal(stacked.csc(data).toarray(), whole.csc(data).toarray())
    with pytest.raises(ValueError, match="stage by stage"):
        Pattern.stacked(fixed, np.array([2, 1]), width, stage_cols)
    with pytest.raises(ValueError, match="inside"):
        Pattern.stacked(fixed, np.array([stages]), width, stage_cols)


def test_pattern_refuses_duplicates() -> None:
    with pytest.raises(ValueError, match="duplicate"):
        Pattern(np.array([0, 1, 0]), np.array([0, 1, 0]), (2, 2))


def test_make_solver() -> None:
    assert isinstance(make_solver("osqp"), OSQPSolver)
    assert isinstance(make_solver("piqp"), PIQPSolver)
    with pytest.raises(ValueError, match="gurobi"):
        make_solver("gurobi")


# --- solving -----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", SOLVERS)
def test_solves_a_projection_with_an_equality(name: str) -> None:
    sol = solve(name, projection_qp())
    assert sol.status == "solved" and sol.solved
    np.testing.assert_allclose(sol.x, [0.6, 0.4, 1.0], atol=TOL[name])
    assert sol.iterations > 0
    assert sol.solve_time >= 0.0


@pytest.mark.parametrize("name", SOLVERS)
def test_infeasible_qp_is_reported_infeasible(name: str) -> None:
    qp = projection_qp()
    qp.b = np.array([3.0])  # x1 + x2 = 3 with 0 <= x <= 1
    sol = solve(name, qp)
    assert sol.status == "infeasible"
    assert not sol.solved
    assert sol.x is None


@pytest.mark.parametrize("name", SOLVERS)
def test_infeasible_through_an_inequality_row(name: str) -> None:
    qp = projection_qp()
    qp.g_l, qp.g_u = np.array([1.5]), np.array([INF])  # x1 - x2 >= 1.5 with 0 <= x <= 1
    sol = solve(name, qp)
    assert sol.status == "infeasible"


@pytest.mark.parametrize("name", SOLVERS)
def test_update_changes_the_solution(name: str) -> None:
    qp = projection_qp()
    solver = make_solver(name)
    solver.setup(qp)
    first = solver.solve()
    assert first.solved
    np.testing.assert_allclose(first.x, [0.6, 0.4, 1.0], atol=TOL[name])

    # new bounds: x1 + x2 = 0.6 (each moves down by 0.4), x3 <= 0.5
    qp.b = np.array([0.6])
    qp.x_u = np.array([1.0, 1.0, 0.5])
    solver.update(qp)
    sol = solver.solve(first.x)
    assert sol.solved
    np.testing.assert_allclose(sol.x, [0.4, 0.2, 0.5], atol=TOL[name])

    # back to x1 + x2 = 1, and the inequality made active: x1 - x2 <= 0 gives x1 = x2 = 0.5
    qp.b = np.array([1.0])
    qp.x_u = np.ones(3)
    qp.g_u = np.array([0.0])
    solver.update(qp)
    sol = solver.solve(sol.x)
    assert sol.solved
    np.testing.assert_allclose(sol.x, [0.5, 0.5, 1.0], atol=TOL[name])

    # new matrix values in the fixed pattern (the explicit zero becomes 1, the others 0): x3 <= 0.3
    qp.ineq_data = np.array([1.0, 0.0, 0.0])
    qp.g_u = np.array([0.3])
    solver.update(qp)
    sol = solver.solve(sol.x)
    assert sol.solved
    np.testing.assert_allclose(sol.x, [0.6, 0.4, 0.3], atol=TOL[name])

    # and an update can make it infeasible
    qp.b = np.array([3.0])
    solver.update(qp)
    assert solver.solve(sol.x).status == "infeasible"


@pytest.mark.parametrize("name", SOLVERS)
def test_larger_random_projection_matches_the_clipped_point(name: str) -> None:
    """Box-constrained projection with a quadratic weight: the answer is the clipped point per coordinate."""
    rng = np.random.default_rng(4)
    n = 40
    w = rng.uniform(0.5, 2.0, n)
    y = rng.normal(scale=2.0, size=n)
    empty = Pattern(np.zeros(0, int), np.zeros(0, int), (0, n))
    qp = QPData(p=sp.diags(w, format="csc"), c=-w * y, eq=empty, eq_data=np.zeros(0), b=np.zeros(0),
                ineq=empty, ineq_data=np.zeros(0), g_l=np.zeros(0), g_u=np.zeros(0),
                x_l=np.full(n, -1.0), x_u=np.full(n, 1.0))
    sol = solve(name, qp)
    assert sol.solved
    best = np.clip(y, -1.0, 1.0)
    np.testing.assert_allclose(sol.x, best, atol=TOL[name])
    if name == "piqp":  # (an interior point method: inside its bounds, its objective within the gap's share)
        assert np.all(np.abs(sol.x) <= 1.0 + 1e-6)

        def f(x: np.ndarray) -> float:
            return float(0.5 * w @ x**2 - (w * y) @ x)

        assert 0.0 <= f(sol.x) - f(best) <= 1e-5 * abs(f(best))


def test_pattern_refuses_entries_outside_its_shape() -> None:
    with pytest.raises(ValueError, match="outside"):
        Pattern(np.array([0, 2]), np.array([0, 1]), (2, 2))


@pytest.mark.parametrize(("n", "h"), [(1, 2), (2, 3), (6, 36)])
def test_the_objective_is_the_sum_of_squared_scaled_accelerations(n: int, h: int) -> None:
    from gomp_ros.core.sqp import _objective_upper, stage_layout

    w = np.linspace(0.5, 2.0, n)
    upper = _objective_upper(n, h, w)
    nq = (h + 1) * n
    assert upper.shape == (2 * nq, 2 * nq) and upper.has_sorted_indices
    full = (upper + sp.triu(upper, k=1).T).toarray()
    np.testing.assert_array_equal(np.tril(upper.toarray(), k=-1), 0.0)
    # x'Px = sum over steps and joints of w_j (v_{i+1,j} - v_{i,j})^2, and nothing of q
    rng = np.random.default_rng(4)
    x = rng.normal(size=2 * nq)
    q, v = stage_layout(x, n)
    assert x @ full @ x == pytest.approx(float((w * np.diff(v, axis=0) ** 2).sum()), rel=1e-12)
    # the q entries (the first n of each stage's 2n) appear nowhere in P
    q_cols = (np.arange(h + 1)[:, None] * 2 * n + np.arange(n)).ravel()
    np.testing.assert_array_equal(full[q_cols], 0.0)
    np.testing.assert_array_equal(q, x.reshape(h + 1, 2 * n)[:, :n])
