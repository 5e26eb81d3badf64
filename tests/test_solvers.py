"""SPDSolver: conjugate gradients against the direct factorization, and its failure mode."""

import numpy as np
import pytest
import scipy.sparse as sp

import helfrich
from helfrich.assembly import mass_matrix, stiffness_matrix
from helfrich.solvers import DIRECT_MAX_UNKNOWNS, REUSED_DIRECT_MAX_UNKNOWNS, SPDSolver, stiffness_solver_method

from conftest import regular_tetrahedron


def lifting_matrix(level=3):
    m = helfrich.irregular_icosphere(level, seed=4)
    M, K = mass_matrix(m.vertices, m.topology), stiffness_matrix(m.vertices, m.topology)
    return (M + 0.05 * K).tocsr(), m.n_vertices


def test_cg_agrees_with_direct():
    """The same SPD system both ways: CG to rtol 1e-12 matches the LU solution to ~1e-10
    (the residual bound times the condition number of this well-conditioned matrix)."""
    A, n = lifting_matrix()
    b = np.random.default_rng(0).standard_normal(n)
    x_lu = SPDSolver(A, "direct").solve(b)
    cg = SPDSolver(A, "cg", rtol=1e-12)
    x_cg = cg.solve(b)
    np.testing.assert_allclose(x_cg, x_lu, rtol=0, atol=1e-9 * np.abs(x_lu).max())
    assert np.linalg.norm(A @ x_cg - b) <= 1e-12 * np.linalg.norm(b) * 1.0001
    assert len(cg.iterations) == 1 and 0 < cg.iterations[0] < 200
    # several right-hand sides at once, column by column
    B = np.column_stack([b, 2 * b, -b])
    np.testing.assert_allclose(cg.solve(B), np.column_stack([x_cg, 2 * x_cg, -x_cg]), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(SPDSolver(A, "direct").solve(B)[:, 1], 2 * x_lu, rtol=1e-12)


def test_warm_start_and_zero_rhs():
    A, n = lifting_matrix(2)
    b = np.ones(n)
    s = SPDSolver(A, "cg", rtol=1e-10)
    x = s.solve(b)
    s.solve(b, x0=x)
    assert s.iterations[-1] <= 1  # started at the solution
    assert np.all(s.solve(np.zeros(n)) == 0)


def test_an_exact_warm_start_returns_at_once():
    """A residual of exactly zero at the start used to give 0/0 in the first step (NaN): a
    regular tetrahedron's uniform H is the lumped warm start's exact solution."""
    A, n = lifting_matrix(2)
    x0 = np.random.default_rng(1).standard_normal(n)
    s = SPDSolver(A, "cg")
    np.testing.assert_array_equal(s.solve(A @ x0, x0=x0), x0)
    assert s.iterations == [0]
    H = helfrich.mean_curvature(regular_tetrahedron())
    assert np.all(np.isfinite(H)) and np.ptp(H) < 1e-12 * H[0]


def test_cg_non_convergence_is_an_error():
    """A system CG cannot solve within its iteration cap (a 1-D Laplacian of 20 000 unknowns,
    condition ~1e8, asked for rtol 1e-14) must raise, not return an unconverged vector."""
    n = 20_000
    A = sp.diags([np.full(n - 1, -1.0), np.full(n, 2.0), np.full(n - 1, -1.0)], [-1, 0, 1], format="csr")
    with pytest.raises(RuntimeError, match="conjugate gradients did not reach rtol=1e-14 in 5000 iterations"):
        SPDSolver(A, "cg", rtol=1e-14).solve(np.ones(n))


def test_method_names():
    A, _ = lifting_matrix(1)
    with pytest.raises(ValueError, match="unknown solver method 'lu'"):
        SPDSolver(A, "lu")
    assert SPDSolver(A, "auto").method == "cg"
    assert stiffness_solver_method(DIRECT_MAX_UNKNOWNS) == "direct"
    assert stiffness_solver_method(DIRECT_MAX_UNKNOWNS + 1) == "amg"
    # a factor reused for many solves (the relaxation's metric) pays off on larger systems
    assert stiffness_solver_method(DIRECT_MAX_UNKNOWNS + 1, reused=True) == "direct"
    assert stiffness_solver_method(REUSED_DIRECT_MAX_UNKNOWNS, reused=True) == "direct"
    assert stiffness_solver_method(REUSED_DIRECT_MAX_UNKNOWNS + 1, reused=True) == "amg"


def h1_metric(level=5):
    """The relaxation's metric B = K + M / R0^2 on an irregular sphere: stiffness-dominated."""
    m = helfrich.irregular_icosphere(level, seed=5)
    M, K = mass_matrix(m.vertices, m.topology), stiffness_matrix(m.vertices, m.topology)
    return (K + M).tocsr(), m.n_vertices


def test_amg_agrees_with_direct_in_few_iterations():
    """Multigrid-preconditioned CG on the stiffness-dominated H1 metric (10k vertices): the LU
    solution to the residual bound, in a small fraction of Jacobi-CG's iterations (measured here:
    AMG 17-18 iterations against 399; the gap grows with the mesh, benchmarks/metric_solve.py)."""
    A, n = h1_metric()
    B = np.random.default_rng(1).standard_normal((n, 3))
    x_lu = SPDSolver(A, "direct").solve(B)
    amg = SPDSolver(A, "amg", rtol=1e-10)
    x_amg = amg.solve(B)
    np.testing.assert_allclose(x_amg, x_lu, rtol=0, atol=1e-7 * np.abs(x_lu).max())
    cg = SPDSolver(A, "cg", rtol=1e-10)
    cg.solve(B[:, 0])
    assert len(amg.iterations) == 3 and max(amg.iterations) * 10 < cg.iterations[0]
    assert stiffness_solver_method(DIRECT_MAX_UNKNOWNS + 1) == "amg"
    with pytest.raises(helfrich.errors.SolverError, match="multigrid-preconditioned CG did not reach rtol=1e-30"):
        SPDSolver(A, "amg", rtol=1e-30).solve(B[:, 0])


def scrambled_sphere(level=3, seed=0):
    m = helfrich.irregular_icosphere(level, seed=seed)
    perm = np.random.default_rng(seed).permutation(m.n_vertices)
    return helfrich.Mesh(m.vertices[perm], np.argsort(perm)[m.faces])


def test_reordering_is_the_symmetric_permutation():
    """The renumbered matrix is P A P^T entry by entry (against SciPy's fancy indexing); each row
    keeps its source row's order (its columns renumbered, not sorted); vectors go forward and back
    unchanged; another pattern is refused."""
    from helfrich.solvers import Reordering

    m = scrambled_sphere()
    t, V = m.topology, m.vertices
    A = mass_matrix(V, t) + 0.1 * stiffness_matrix(V, t)
    A = sp.csr_matrix((A.data, A.indices, A.indptr), shape=A.shape)
    R = Reordering.reverse_cuthill_mckee(t.pattern.indptr, t.pattern.indices)
    assert sorted(R.perm.tolist()) == list(range(m.n_vertices))
    Ap = R.matrix(A)
    ref = A[R.perm][:, R.perm].tocsr()
    ref.sort_indices()
    np.testing.assert_array_equal(Ap.indptr, ref.indptr)
    Ap_sorted = Ap.copy()
    Ap_sorted.sort_indices()
    np.testing.assert_array_equal(Ap_sorted.indices, ref.indices)
    np.testing.assert_array_equal(Ap_sorted.data, ref.data)
    inv = np.argsort(R.perm)
    for k in (0, 1, m.n_vertices // 2, m.n_vertices - 1):  # row k is old row perm[k], in its order
        old = slice(A.indptr[R.perm[k]], A.indptr[R.perm[k] + 1])
        np.testing.assert_array_equal(Ap.indices[Ap.indptr[k]:Ap.indptr[k + 1]], inv[A.indices[old]])
        np.testing.assert_array_equal(Ap.data[Ap.indptr[k]:Ap.indptr[k + 1]], A.data[old])
    x = np.random.default_rng(1).normal(size=m.n_vertices)
    np.testing.assert_array_equal(R.backward(R.forward(x)), x)
    # the bandwidth of the renumbered pattern is far below the scrambled one's
    rows = np.repeat(np.arange(m.n_vertices), np.diff(Ap.indptr))
    rows0 = np.repeat(np.arange(m.n_vertices), np.diff(A.indptr))
    assert np.abs(rows - Ap.indices).max() < 0.2 * np.abs(rows0 - A.indices).max()
    with pytest.raises(ValueError, match="sparsity pattern"):
        R.matrix(sp.identity(m.n_vertices, format="csr"))


def test_reordered_cg_gives_the_same_solutions(monkeypatch):
    """With the threshold lowered, the estimators' CG solves run on the renumbering: kappa and
    the energy agree with the plain solves to rounding, with the same iteration counts. Below
    the threshold there is no reordering."""
    import helfrich.solvers as solvers

    m = scrambled_sphere()
    assert m.topology.cg_reordering is None  # 642 vertices: below REORDER_MIN_UNKNOWNS
    plain = helfrich.curvature_state(m, "regularized")
    monkeypatch.setattr(solvers, "REORDER_MIN_UNKNOWNS", 0)
    monkeypatch.setattr(solvers, "LOCAL_LINES_PER_ENTRY", -1.0)  # 642 vertices are all in cache: no numbering is
    m2 = helfrich.Mesh(m.vertices, m.faces)
    assert m2.topology.cg_reordering is not None
    for method in ("regularized", "consistent"):
        st = helfrich.curvature_state(m2, method)
        assert st.solver.reordering is m2.topology.cg_reordering
        ref = plain if method == "regularized" else helfrich.curvature_state(m, method)
        np.testing.assert_allclose(st.kappa, ref.kappa, rtol=0, atol=1e-9 * np.abs(ref.kappa).max())
        assert st.solver.iterations == ref.solver.iterations
    assert helfrich.bending_energy(m2) == pytest.approx(helfrich.bending_energy(m), rel=1e-9)


def test_with_rtol_shares_the_setup_and_iterates_to_its_own_tolerance():
    """A copy iterating to another tolerance reuses the matrix (and renumbering) of the original,
    keeps its own iteration log, and refines a loose solution from a warm start in fewer
    iterations than a cold solve; the direct method's tolerance is exact (0)."""
    A, n = lifting_matrix()
    b = np.random.default_rng(3).standard_normal(n)
    loose = SPDSolver(A, "cg", rtol=1e-6)
    x6 = loose.solve(b)
    tight = loose.with_rtol(1e-11)
    assert tight._A_cg is loose._A_cg and tight.rtol == 1e-11 and loose.rtol == 1e-6
    x11 = tight.solve(b, x0=x6)
    cold = SPDSolver(A, "cg", rtol=1e-11)
    cold.solve(b)
    assert loose.iterations == [loose.iterations[0]] and len(tight.iterations) == 1
    assert tight.iterations[0] < cold.iterations[0]
    assert np.linalg.norm(A @ x11 - b) <= 1e-11 * np.linalg.norm(b) * 1.0001
    assert np.linalg.norm(A @ x6 - b) > 1e-11 * np.linalg.norm(b)  # the refinement had work to do
    assert loose.achieved_rtol == 1e-6 and SPDSolver(A, "direct").achieved_rtol == 0.0


@pytest.mark.parametrize("unit", [1.0, 1e-30, 1e30])
def test_single_precision_cg_meets_its_tolerance_in_double_precision(unit):
    """Solves at rtol >= SINGLE_PRECISION_MIN_RTOL iterate in single precision with reliable
    updates: the double-precision residual still meets rtol, the iterations stay within two of
    double-precision CG's (the same Krylov method), and a matrix in any unit (1e-30 or 1e30,
    beyond single precision's range of 1e-38 to 3e38 once squared) neither overflows nor
    underflows."""
    from helfrich.solvers import SINGLE_PRECISION_MIN_RTOL, _pcg

    A, n = lifting_matrix()
    A = (A * unit).tocsr()
    b = np.random.default_rng(5).standard_normal(n) * unit
    x_lu = SPDSolver(A, "direct").solve(b)
    for rtol in (1e-6, 1e-8, SINGLE_PRECISION_MIN_RTOL):
        mixed = SPDSolver(A, "cg", rtol=rtol)
        x = mixed.solve(b, x0=np.zeros(n))
        assert mixed._single_cache is not None and mixed._single_cache[0].dtype == np.float32
        assert x.dtype == np.float64 and np.linalg.norm(A @ x - b) <= rtol * np.linalg.norm(b)
        double = SPDSolver(A, "cg", rtol=rtol)
        double._single_cache = None
        log = []
        _pcg(double._A_cg, b, double._dinv, rtol, None, log)
        assert abs(mixed.iterations[0] - log[0]) <= 2
        np.testing.assert_allclose(x, x_lu, rtol=0, atol=100 * rtol * np.abs(x_lu).max())
    tight = SPDSolver(A, "cg", rtol=1e-10)
    tight.solve(b)
    assert tight._single_cache is None  # the energies' solves stay in double precision


def test_single_precision_cg_non_convergence_is_an_error():
    """The single-precision path stops at its iteration cap with the same clear error."""
    n = 20_000
    L = sp.diags([-np.ones(n - 1), 2.0 * np.ones(n), -np.ones(n - 1)], [-1, 0, 1], format="csr")
    with pytest.raises(RuntimeError, match="conjugate gradients did not reach rtol=1e-08 in 5000 iterations"):
        SPDSolver(L, "cg", rtol=1e-8).solve(np.ones(n))


def test_a_solve_that_need_not_be_smooth_may_iterate_in_single_precision():
    """smooth=False takes the single-precision path at the energies' tolerance 1e-10 too (the
    adjoints of a gradient), still meeting the residual in double precision."""
    A, n = lifting_matrix()
    b = np.random.default_rng(7).standard_normal(n)
    s = SPDSolver(A, "cg", rtol=1e-10)
    x = s.solve(b)
    assert s._single_cache is None
    y = s.solve(b, smooth=False)
    assert s._single_cache is not None
    assert np.linalg.norm(A @ y - b) <= 1e-10 * np.linalg.norm(b)
    np.testing.assert_allclose(y, x, rtol=0, atol=1e-8 * np.abs(x).max())
    Y = s.solve(np.column_stack([b, -b]), smooth=False)
    np.testing.assert_allclose(Y[:, 1], -Y[:, 0], rtol=0, atol=1e-8 * np.abs(x).max())


def test_numbering_locality_counts_the_cache_lines_that_blocks_of_rows_read():
    """Against a direct count (Python sets of column // 16 per block of 2048 rows, 32 blocks spread
    evenly): a banded pattern reads about 1/16 of a line per entry more than its own rows, a
    random renumbering of it ten times more, and ``perm`` judges the renumbered
    pattern without building it."""
    from helfrich.solvers import numbering_locality

    n = 100_000
    A = sp.diags([np.ones(n - 3), np.ones(n), np.ones(n - 3)], [-3, 0, 3], format="csr")
    A.sort_indices()
    rng = np.random.default_rng(0)
    perm = rng.permutation(n)
    B = A[perm][:, perm].tocsr()

    def direct(M):
        starts = np.linspace(0, n - 2048, 32).astype(np.int64)
        lines = sum(len({c // 16 for r in range(s, s + 2048) for c in M.indices[M.indptr[r]:M.indptr[r + 1]]})
                    for s in starts)
        entries = sum(M.indptr[s + 2048] - M.indptr[s] for s in starts)
        return lines / entries

    banded = numbering_locality(A.indptr, A.indices)
    assert banded == pytest.approx(direct(A), rel=1e-12)
    assert 1 / 48 < banded < 1 / 40  # 2054 columns in 129 lines per 6144 entries
    scattered = numbering_locality(B.indptr, B.indices)
    assert scattered == pytest.approx(direct(B), rel=1e-12) and scattered > 10 * banded
    inv = np.argsort(perm)  # B renumbered by inv is A again: judged as A
    assert numbering_locality(B.indptr, B.indices, inv) == pytest.approx(banded, rel=1e-12)


def test_first_appearance_and_its_errors():
    from helfrich.solvers import first_appearance

    F = np.array([[2, 0, 4], [4, 0, 1], [3, 1, 4]])
    np.testing.assert_array_equal(first_appearance(F, 5), [2, 0, 4, 1, 3])
    with pytest.raises(ValueError, match="4 of the 6 vertices"):
        first_appearance(np.array([[0, 1, 2], [2, 1, 5]]), 6)


def test_cg_numbering_is_the_own_the_faces_or_rcm():
    """Above REORDER_MIN_UNKNOWNS: a generated icosphere's own numbering is local, so its solves
    run on it (no renumbering to set up); with its vertices renumbered at random but its faces in
    order, the order in which the faces name the vertices is local again and is taken; with the
    faces shuffled as well, reverse Cuthill-McKee (scipy's permutation), whose numbering is local."""
    from scipy.sparse.csgraph import reverse_cuthill_mckee

    from helfrich.solvers import LOCAL_LINES_PER_ENTRY, REORDER_MIN_UNKNOWNS, numbering_locality

    m = helfrich.icosphere(7)
    assert m.n_vertices >= REORDER_MIN_UNKNOWNS
    assert m.topology.cg_reordering is None
    rng = np.random.default_rng(3)
    perm = rng.permutation(m.n_vertices)
    inv = np.argsort(perm)
    F = inv[m.faces]
    scrambled = helfrich.Mesh(m.vertices[perm], F)
    p = scrambled.topology.pattern
    assert numbering_locality(p.indptr, p.indices) > 0.5
    R = scrambled.topology.cg_reordering
    np.testing.assert_array_equal(R.perm, helfrich.solvers.first_appearance(F, m.n_vertices))
    assert numbering_locality(R.indptr, R.indices) <= LOCAL_LINES_PER_ENTRY
    shuffled = helfrich.Mesh(m.vertices[perm], F[rng.permutation(F.shape[0])])
    R = shuffled.topology.cg_reordering
    p = shuffled.topology.pattern
    graph = sp.csr_matrix((np.ones(p.indices.size), p.indices, p.indptr), shape=(m.n_vertices,) * 2)
    np.testing.assert_array_equal(R.perm, reverse_cuthill_mckee(graph, symmetric_mode=True))
    assert numbering_locality(R.indptr, R.indices) <= LOCAL_LINES_PER_ENTRY
