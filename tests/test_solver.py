"""The correction solver on tiny graphs with known optima, and its derivatives."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from test_compiled import C_COMPILER, needs_compiler

from demo2robot.correct import (
    ChainEdges,
    CorrectionProblem,
    GraspEdges,
    State,
    UnaryEdges,
    evaluate_cost,
    solve,
)
from demo2robot.correct.solver import SolverOptions, linearize
from demo2robot.se3 import SE3

EYE6 = np.eye(6)


@pytest.fixture(params=["numpy", "compiled", "numba"])
def kernels(request, monkeypatch):
    """The test with each of the solver's kernels (numpy and LAPACK, numba's compiled ahead of
    time and just in time): every solve, linearization and cost takes them, whatever
    ``SolverOptions.kernels`` says."""
    from demo2robot import compiled
    from demo2robot.correct import solver

    if request.param == "compiled" and C_COMPILER is None:
        pytest.skip("no C compiler to build the compiled kernels with")
    chosen = solver.kernels_for(request.param, 0)
    expected = {"numpy": "arrays", "compiled": compiled.PREFIX, "numba": "kernels"}
    assert expected[request.param] in chosen.__name__
    monkeypatch.setattr(solver, "kernels_for", lambda choice, n_frames: chosen)
    return chosen


# tight enough that the linear convergence of Gauss-Newton on a non-zero-residual problem
# reaches ~1e-8 in the vertex values (the cost is flat to 1e-15 there)
TIGHT = SolverOptions(relative_tolerance=1e-15, max_iterations=100)


def translations(*ts):
    return SE3(np.broadcast_to(np.eye(3), (len(ts), 3, 3)).copy(), np.array(ts, dtype=float))


def rotations_z(*angles):
    return SE3(
        Rotation.from_euler("z", np.array(angles)[:, None]).as_matrix(), np.zeros((len(angles), 3))
    )


def static_chain(n):
    """An object chain that contributes nothing: at the identity, measured there."""
    ident = SE3.identity(n)
    return (
        UnaryEdges(np.arange(n), ident, np.broadcast_to(EYE6, (n, 6, 6)).copy()),
        ChainEdges(SE3.identity(n - 1), np.broadcast_to(EYE6, (n - 1, 6, 6)).copy()),
    )


def no_grasps():
    return SE3.concatenate([]), GraspEdges(
        np.zeros(0, np.intp), np.zeros(0, np.intp), np.zeros((0, 6, 6))
    )


def two_pose_problem(z0: SE3, z1: SE3, z01: SE3, start: SE3) -> CorrectionProblem:
    obj_prior, obj_chain = static_chain(2)
    grasp, gedges = no_grasps()
    return CorrectionProblem(
        hand=start,
        obj=SE3.identity(2),
        grasp=grasp,
        hand_prior=UnaryEdges(np.arange(2), SE3.concatenate([z0, z1]), np.stack([EYE6, EYE6])),
        object_prior=obj_prior,
        hand_smooth=ChainEdges(z01, EYE6[None].copy()),
        object_smooth=obj_chain,
        grasp_edges=gedges,
    )


def test_two_pose_graph_translation():
    # min x0^2 + (x1 - 1)^2 + (x1 - x0 - 2)^2  ->  x0 = -1/3, x1 = 4/3, cost 1/2 * 3 * (1/3)^2
    p = two_pose_problem(
        translations([0, 0, 0]),
        translations([1, 0, 0]),
        translations([2, 0, 0]),
        start=translations([0.3, -0.2, 0.1], [0.5, 0.4, -0.3]),
    )
    state, summary = solve(p, TIGHT)
    np.testing.assert_allclose(state.hand.translation[:, 0], [-1 / 3, 4 / 3], atol=1e-7)
    np.testing.assert_allclose(state.hand.translation[:, 1:], 0.0, atol=1e-7)
    np.testing.assert_allclose(
        state.hand.rotation, np.broadcast_to(np.eye(3), (2, 3, 3)), atol=1e-7
    )
    assert summary.final_cost == pytest.approx(1 / 6, rel=1e-9)
    assert summary.initial_cost > summary.final_cost
    assert summary.converged


def test_two_pose_graph_rotation():
    # the same problem in the angle about z: theta0 = -0.1, theta1 = 0.4
    p = two_pose_problem(
        rotations_z(0.0), rotations_z(0.3), rotations_z(0.6), rotations_z(0.2, -0.1)
    )
    state, summary = solve(p, TIGHT)
    angles = Rotation.from_matrix(state.hand.rotation).as_euler("xyz")
    np.testing.assert_allclose(angles[:, 2], [-0.1, 0.4], atol=1e-7)
    np.testing.assert_allclose(angles[:, :2], 0.0, atol=1e-7)
    assert summary.final_cost == pytest.approx(0.5 * 3 * 0.1**2, rel=1e-9)


def test_three_pose_graph_with_grasp(kernels):
    """Hand, object and grasp vertex of one frame plus a second frame; translations only.

    All measurements are translations along x. Then no rotation lowers the cost to first
    order (the lever arms are parallel to the residuals), the rotations stay at the identity,
    and the optimum is the solution of an ordinary linear least-squares problem in the x
    coordinates, computed here independently.
    """
    zh = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    zo = np.array([[0.5, 0.0, 0.0], [1.2, 0.0, 0.0]])
    wh, wo, wg, ws = 1.0, 2.0, 3.0, 0.5
    obj_init = translations(*zo)
    hand_init = translations(*zh)
    problem = CorrectionProblem(
        hand=hand_init,
        obj=obj_init,
        grasp=translations([0.0, 0.0, 0.0]),
        hand_prior=UnaryEdges(np.arange(2), hand_init, np.stack([wh * EYE6] * 2)),
        object_prior=UnaryEdges(np.arange(2), obj_init, np.stack([wo * EYE6] * 2)),
        hand_smooth=ChainEdges(translations(zh[1] - zh[0]), ws * EYE6[None]),
        object_smooth=ChainEdges(translations(zo[1] - zo[0]), ws * EYE6[None]),
        grasp_edges=GraspEdges(np.arange(2), np.zeros(2, np.intp), np.stack([wg * EYE6] * 2)),
    )
    state, summary = solve(problem, TIGHT)
    # unknowns per axis: h0 h1 o0 o1 g ; rows are whitened residuals
    rows, rhs = [], []

    def row(coeffs, value, w):
        rows.append(w * np.array(coeffs, dtype=float))
        rhs.append(w * value)

    for ax in range(1):
        row([1, 0, 0, 0, 0], zh[0, ax], wh)
        row([0, 1, 0, 0, 0], zh[1, ax], wh)
        row([0, 0, 1, 0, 0], zo[0, ax], wo)
        row([0, 0, 0, 1, 0], zo[1, ax], wo)
        row([-1, 1, 0, 0, 0], zh[1, ax] - zh[0, ax], ws)
        row([0, 0, -1, 1, 0], zo[1, ax] - zo[0, ax], ws)
        row([1, 0, -1, 0, -1], 0.0, wg)
        row([0, 1, 0, -1, -1], 0.0, wg)
        x = np.linalg.lstsq(np.array(rows), np.array(rhs), rcond=None)[0]
        np.testing.assert_allclose(state.hand.translation[:, ax], x[:2], atol=1e-7)
        np.testing.assert_allclose(state.obj.translation[:, ax], x[2:4], atol=1e-7)
        np.testing.assert_allclose(state.grasp.translation[0, ax], x[4], atol=1e-7)
    for X in (state.hand, state.obj, state.grasp):
        np.testing.assert_allclose(X.translation[:, 1:], 0.0, atol=1e-7)
        np.testing.assert_allclose(
            X.rotation, np.broadcast_to(np.eye(3), X.rotation.shape), atol=1e-7
        )
    assert summary.final_cost < summary.initial_cost


def random_problem(rng, n=12, k=2, scale=0.3):
    """A random graph with rotations, two manipulation segments and an unobserved gap."""

    def rand_poses(m, s=scale):
        return SE3.exp(rng.normal(scale=s, size=(m, 6)))

    H, O = rand_poses(n), rand_poses(n)
    hand_obs = np.setdiff1d(np.arange(n), [4, 5, 6])
    segs = [np.arange(2, 6), np.arange(8, 11)]
    gidx = np.concatenate(segs)
    gseg = np.concatenate([np.full(len(s), i) for i, s in enumerate(segs)])

    def infos(m):
        A = rng.normal(size=(m, 6, 6)) * 0.3 + np.eye(6) * 2.0
        return np.triu(A)  # any square root of a positive definite information

    return CorrectionProblem(
        hand=H,
        obj=O,
        grasp=rand_poses(k),
        hand_prior=UnaryEdges(hand_obs, rand_poses(len(hand_obs)), infos(len(hand_obs))),
        object_prior=UnaryEdges(np.arange(n), rand_poses(n), infos(n)),
        hand_smooth=ChainEdges(rand_poses(n - 1, 0.1), infos(n - 1)),
        object_smooth=ChainEdges(rand_poses(n - 1, 0.1), infos(n - 1)),
        grasp_edges=GraspEdges(gidx, gseg.astype(np.intp), infos(len(gidx))),
    )


def _perturbed(state: State, which: str, i: int, d: np.ndarray) -> State:
    parts = {"hand": state.hand, "obj": state.obj, "grasp": state.grasp}
    X = parts[which]
    delta = np.zeros((len(X), 6))
    delta[i] = d
    parts[which] = X @ SE3.exp(delta)
    return State(parts["hand"], parts["obj"], parts["grasp"])


def test_gradient_matches_finite_differences_of_the_cost(kernels):
    rng = np.random.default_rng(3)
    p = random_problem(rng)
    state = State(p.hand, p.obj, p.grasp)
    lin = linearize(p, state)
    assert lin.cost == pytest.approx(evaluate_cost(p, state), rel=1e-12)
    eps = 1e-6
    for which, grad in (("hand", lin.bx[:, :6]), ("obj", lin.bx[:, 6:]), ("grasp", lin.bg)):
        for i in range(len(grad)):
            for k in range(6):
                d = np.zeros(6)
                d[k] = eps
                fd = (
                    evaluate_cost(p, _perturbed(state, which, i, d))
                    - evaluate_cost(p, _perturbed(state, which, i, -d))
                ) / (2 * eps)
                assert fd == pytest.approx(grad[i, k], rel=1e-5, abs=1e-5), (which, i, k)


def test_optimum_is_stationary_and_lower_than_neighbours(kernels):
    rng = np.random.default_rng(7)
    p = random_problem(rng)
    state, summary = solve(p, TIGHT)
    assert summary.converged
    lin = linearize(p, state)
    # the initial gradient is ~10; a cost-based stop cannot see below the cost's rounding
    # (~1e-14 relative), which leaves gradients of ~1e-7 at this problem's curvature
    assert np.abs(lin.bx).max() < 1e-6 and np.abs(lin.bg).max() < 1e-6
    for _ in range(20):
        which = ["hand", "obj", "grasp"][rng.integers(3)]
        n = len(getattr(state, which))
        d = rng.normal(scale=1e-3, size=6)
        assert (
            evaluate_cost(p, _perturbed(state, which, int(rng.integers(n)), d)) > summary.final_cost
        )


def _dense_normal_equations(lin, n, k, segment_of_frame):
    """The normal matrix and gradient assembled densely from the linearization's blocks."""
    N = 12 * n
    A = np.zeros((N + 6 * k, N + 6 * k))
    band = lin.band  # band[j, d] = A[j + d, j]
    for d in range(band.shape[1]):
        j = np.arange(N - d)
        A[j + d, j] = band[: N - d, d]
        A[j, j + d] = band[: N - d, d]
    for e, (i, s) in enumerate(segment_of_frame):
        A[12 * i : 12 * i + 12, N + 6 * s : N + 6 * s + 6] = lin.B[e]
        A[N + 6 * s : N + 6 * s + 6, 12 * i : 12 * i + 12] = lin.B[e].T
    for s in range(k):
        A[N + 6 * s : N + 6 * s + 6, N + 6 * s : N + 6 * s + 6] = lin.C[s]
    return A, np.concatenate([lin.bx.ravel(), lin.bg.ravel()])


def _normal_equations_at_start(p: CorrectionProblem):
    """The start state, its linearization and the dense normal matrix and gradient."""
    state = State(p.hand, p.obj, p.grasp)
    lin = linearize(p, state)
    g = p.grasp_edges
    A, b = _dense_normal_equations(
        lin, p.n_frames, p.n_grasps, zip(g.index, g.segment, strict=True)
    )
    return state, lin, A, b


def _whitened_residuals(p: CorrectionProblem, state: State) -> np.ndarray:
    """Every edge's ``L e`` stacked, from the numpy SE(3) module (independent of the kernels)."""
    H, O, G = state.hand, state.obj, state.grasp
    errors = []
    for u, X in ((p.hand_prior, H), (p.object_prior, O)):
        errors.append((u.sqrt_info, (u.measurement.inv() @ X[u.index]).log()))
    for c, X in ((p.hand_smooth, H), (p.object_smooth, O)):
        errors.append((c.sqrt_info, (c.measurement.inv() @ X[:-1].inv() @ X[1:]).log()))
    g = p.grasp_edges
    errors.append((g.sqrt_info, (G[g.segment].inv() @ O[g.index].inv() @ H[g.index]).log()))
    return np.concatenate([np.einsum("mij,mj->mi", L, e) for L, e in errors]).ravel()


@pytest.mark.parametrize("part_frames", [2048, 3])
def test_normal_matrix_is_gauss_newton_of_the_finite_difference_jacobian(
    part_frames, monkeypatch, kernels
):
    """``J'J`` and ``J'r`` of the kernels against a central-difference Jacobian of the
    residuals computed with numpy, in the solver's order of unknowns; in one part, and cut
    into parts of 3 frames (a grasp segment and the binary edges cross the cuts)."""
    from demo2robot.correct import solver

    monkeypatch.setattr(solver, "PART_FRAMES", part_frames)
    p = random_problem(np.random.default_rng(13))
    n, k = p.n_frames, p.n_grasps
    state, lin, A, b = _normal_equations_at_start(p)
    r = _whitened_residuals(p, state)
    assert lin.cost == pytest.approx(0.5 * r @ r, rel=1e-12)
    columns = []
    unknowns = [(w, i) for i in range(n) for w in ("hand", "obj")] + [
        ("grasp", s) for s in range(k)
    ]
    eps = 1e-6
    for which, i in unknowns:
        for c in range(6):
            d = np.zeros(6)
            d[c] = eps
            plus = _whitened_residuals(p, _perturbed(state, which, i, d))
            minus = _whitened_residuals(p, _perturbed(state, which, i, -d))
            columns.append((plus - minus) / (2 * eps))
    J = np.stack(columns, axis=1)
    scale = np.abs(J.T @ J).max()
    np.testing.assert_allclose(A, J.T @ J, atol=1e-7 * scale)
    np.testing.assert_allclose(b, J.T @ r, atol=1e-7 * np.abs(J.T @ r).max())


def _split(monkeypatch, split: bool, p: CorrectionProblem, kernels) -> None:
    """Cut ``p``'s chain at a separator frame (as the solver does from ``SPLIT_FRAMES`` frames
    on) or not, and check that it is."""
    from demo2robot.correct import solver

    if split:
        monkeypatch.setattr(solver, "SPLIT_FRAMES", 2)
    assert (solver._prepare(p, kernels).cut is not None) == split


@pytest.mark.parametrize("split", [False, True])
@pytest.mark.parametrize("gap, relabel", [(False, False), (True, False), (False, True)])
def test_banded_schur_solve_matches_a_dense_solve(gap, relabel, split, monkeypatch, kernels):
    """Long chains (the Schur columns' tails are followed and cut; the last two grasps'
    overlap) against numpy's dense solve; also with the grasps numbered out of time order, and
    cut at a separator frame (frame 200, in the gap: the sides' columns reach it)."""
    from demo2robot.correct.solver import _prepare, solve_normal_equations

    rng = np.random.default_rng(11)
    n = 400
    H, O = SE3.exp(rng.normal(scale=0.2, size=(n, 6))), SE3.exp(rng.normal(scale=0.2, size=(n, 6)))
    obs = np.arange(0, n, 2)
    if gap:  # an unobserved stretch of the hand right after the first segment slows the decay
        obs = obs[(obs < 120) | (obs > 220)]
    segs = [np.arange(30, 110), np.arange(250, 300), np.arange(310, 330)]
    gidx = np.concatenate(segs)
    labels = [2, 0, 1] if relabel else [0, 1, 2]
    gseg = np.concatenate([np.full(len(s), labels[i]) for i, s in enumerate(segs)]).astype(np.intp)
    eye = lambda m, w: np.broadcast_to(np.eye(6) * w, (m, 6, 6)).copy()  # noqa: E731
    p = CorrectionProblem(
        hand=H,
        obj=O,
        grasp=SE3.exp(rng.normal(scale=0.2, size=(3, 6))),
        hand_prior=UnaryEdges(
            obs, SE3.exp(rng.normal(scale=0.2, size=(len(obs), 6))), eye(len(obs), 1.0)
        ),
        object_prior=UnaryEdges(
            np.arange(1, n, 2), SE3.exp(rng.normal(scale=0.2, size=(n // 2, 6))), eye(n // 2, 2.0)
        ),
        hand_smooth=ChainEdges(SE3.exp(rng.normal(scale=0.05, size=(n - 1, 6))), eye(n - 1, 5.0)),
        object_smooth=ChainEdges(SE3.exp(rng.normal(scale=0.05, size=(n - 1, 6))), eye(n - 1, 5.0)),
        grasp_edges=GraspEdges(gidx, gseg, eye(len(gidx), 3.0)),
    )
    _split(monkeypatch, split, p, kernels)
    lin = linearize(p, State(p.hand, p.obj, p.grasp))
    A, b = _dense_normal_equations(lin, n, 3, zip(gidx, gseg, strict=True))
    lam = 1e-3
    A_damped = A + lam * np.diag(np.maximum(np.diag(A), 1e-6))
    expected = np.linalg.solve(A_damped, -b)
    dx, dg = solve_normal_equations(_prepare(p, kernels), lin, lam, 1e-6)
    got = np.concatenate([dx.ravel(), dg.ravel()])
    np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-11 * np.abs(expected).max())


@pytest.mark.parametrize("split", [False, True])
def test_schur_tail_reaching_the_end_of_the_chain(split, monkeypatch, kernels):
    """Weak priors and stiff chains: the Schur column's tail does not decay before the end (of
    the chain, or of the upper side of a separator frame, coupling the grasp to it)."""
    from demo2robot.correct.solver import _prepare, solve_normal_equations

    rng = np.random.default_rng(5)
    n = 104
    H, O = SE3.exp(rng.normal(scale=0.2, size=(n, 6))), SE3.exp(rng.normal(scale=0.2, size=(n, 6)))
    eye = lambda m, w: np.broadcast_to(np.eye(6) * w, (m, 6, 6)).copy()  # noqa: E731
    seg = np.arange(5, 39)
    p = CorrectionProblem(
        hand=H,
        obj=O,
        grasp=SE3.exp(rng.normal(scale=0.2, size=(1, 6))),
        hand_prior=UnaryEdges(
            np.arange(0, n, 3),
            SE3.exp(rng.normal(scale=0.2, size=(len(range(0, n, 3)), 6))),
            eye(len(range(0, n, 3)), 0.01),
        ),
        object_prior=UnaryEdges(
            np.arange(n), SE3.exp(rng.normal(scale=0.2, size=(n, 6))), eye(n, 0.01)
        ),
        hand_smooth=ChainEdges(SE3.exp(rng.normal(scale=0.05, size=(n - 1, 6))), eye(n - 1, 50.0)),
        object_smooth=ChainEdges(
            SE3.exp(rng.normal(scale=0.05, size=(n - 1, 6))), eye(n - 1, 50.0)
        ),
        grasp_edges=GraspEdges(seg, np.zeros(len(seg), np.intp), eye(len(seg), 3.0)),
    )
    _split(monkeypatch, split, p, kernels)
    lin = linearize(p, State(p.hand, p.obj, p.grasp))
    A, b = _dense_normal_equations(lin, n, 1, zip(seg, np.zeros(len(seg), int), strict=True))
    expected = np.linalg.solve(A, -b)
    dx, dg = solve_normal_equations(_prepare(p, kernels), lin, 0.0, 1e-6)
    got = np.concatenate([dx.ravel(), dg.ravel()])
    # weak priors and stiff chains (slow decay, condition ~1e7): both solves lose digits
    np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-8 * np.abs(expected).max())


def test_threads_and_parts_do_not_change_the_answer(monkeypatch, kernels):
    """The parts and the separator are the same on any machine, and the threads only run them:
    one thread and three give bit-identical optima; parts of 5 frames and a cut chain agree with
    one part and one factor to rounding."""
    from demo2robot.correct import solver

    rng = np.random.default_rng(3)
    p = random_problem(rng, n=40)
    monkeypatch.setattr(solver, "PART_FRAMES", 5)
    _split(monkeypatch, True, p, kernels)  # and the sides are factored side by side
    one, s1 = solve(p, SolverOptions(threads=1))
    three, s3 = solve(p, SolverOptions(threads=3))
    for a, b in ((one.hand, three.hand), (one.obj, three.obj), (one.grasp, three.grasp)):
        np.testing.assert_array_equal(a.rotation, b.rotation)
        np.testing.assert_array_equal(a.translation, b.translation)
    assert s1.costs == s3.costs
    monkeypatch.setattr(solver, "PART_FRAMES", 2048)
    monkeypatch.setattr(solver, "SPLIT_FRAMES", 4096)
    whole, _ = solve(p, SolverOptions(threads=1))
    np.testing.assert_allclose(whole.hand.translation, one.hand.translation, atol=1e-9)
    np.testing.assert_allclose(whole.obj.rotation, one.obj.rotation, atol=1e-9)
    with pytest.raises(ValueError, match="threads"):
        SolverOptions(threads=0)


def _long_problem(rng, n=200):
    """``n`` frames with grasp segments and gaps across the kernel's runs of
    ``kernels.SWEEP_FRAMES`` frames (64) and the solver's parts (set by the tests)."""

    def rand_poses(m, s=0.3):
        return SE3.exp(rng.normal(scale=s, size=(m, 6)))

    def infos(m):
        return np.triu(rng.normal(size=(m, 6, 6)) * 0.3 + np.eye(6) * 2.0)

    hand_obs = np.setdiff1d(np.arange(n), np.arange(60, 70))
    obj_obs = np.setdiff1d(np.arange(n), np.arange(125, 131))
    segs = [np.arange(55, 75), np.arange(126, 131), np.arange(191, n)]
    return CorrectionProblem(
        hand=rand_poses(n),
        obj=rand_poses(n),
        grasp=rand_poses(len(segs)),
        hand_prior=UnaryEdges(hand_obs, rand_poses(len(hand_obs)), infos(len(hand_obs))),
        object_prior=UnaryEdges(obj_obs, rand_poses(len(obj_obs)), infos(len(obj_obs))),
        hand_smooth=ChainEdges(rand_poses(n - 1, 0.1), infos(n - 1)),
        object_smooth=ChainEdges(rand_poses(n - 1, 0.1), infos(n - 1)),
        grasp_edges=GraspEdges(
            np.concatenate(segs),
            np.concatenate([np.full(len(s), i, np.intp) for i, s in enumerate(segs)]),
            infos(sum(len(s) for s in segs)),
        ),
    )


def _retracted(state: State, d: np.ndarray) -> State:
    """``state`` moved by ``d`` in the solver's order of unknowns: per frame [hand, object],
    then the grasps."""
    n = len(state.hand)
    dx, dg = d[: 12 * n].reshape(n, 12), d[12 * n :].reshape(-1, 6)
    return State(
        state.hand @ SE3.exp(dx[:, :6]), state.obj @ SE3.exp(dx[:, 6:]), state.grasp @ SE3.exp(dg)
    )


@pytest.mark.parametrize("part_frames", [2048, 50])
def test_long_normal_matrix_against_directional_derivatives(part_frames, monkeypatch, kernels):
    """``u' A v = (J u) . (J v)`` and ``A``'s gradient ``J' r`` against ``r . (J v)`` on a
    200-frame graph, ``J v`` by central differences of the numpy residuals along random
    directions of all unknowns at once: every entry of the normal matrix and the gradient takes
    part, across the kernel's runs of frames and the solver's parts."""
    from demo2robot.correct import solver

    monkeypatch.setattr(solver, "PART_FRAMES", part_frames)
    rng = np.random.default_rng(5)
    p = _long_problem(rng)
    state, _, A, b = _normal_equations_at_start(p)
    r = _whitened_residuals(p, state)
    eps = 1e-5

    def jv(v):
        return (
            _whitened_residuals(p, _retracted(state, eps * v))
            - _whitened_residuals(p, _retracted(state, -eps * v))
        ) / (2 * eps)

    for _ in range(4):
        u, v = rng.normal(size=(2, len(b)))
        ju, jvv = jv(u), jv(v)
        assert u @ A @ v == pytest.approx(ju @ jvv, rel=1e-7)
        assert v @ A @ v == pytest.approx(jvv @ jvv, rel=1e-7)
        assert b @ v == pytest.approx(r @ jvv, rel=1e-7)


def test_a_reused_band_is_overwritten_everywhere(monkeypatch, kernels):
    """The kernel zeroes the band's rows itself as it reaches them: a reused band full of NaN
    gives the normal matrix of a fresh one, to the bit, with parts and runs of frames."""
    from demo2robot.correct import arrays, solver

    monkeypatch.setattr(solver, "PART_FRAMES", 50)
    p = _long_problem(np.random.default_rng(6))
    edges = solver._prepare(p, kernels)
    V = solver._Vertices.of(State(p.hand, p.obj, p.grasp))
    fresh = solver._accumulate(edges, V, arrays.NORMAL)
    assert fresh.band is not None
    garbage = np.full_like(fresh.band, np.nan)
    reused = solver._accumulate(edges, V, arrays.NORMAL, None, garbage)
    assert reused.band is garbage
    np.testing.assert_array_equal(reused.band, fresh.band)
    np.testing.assert_array_equal(reused.bx, fresh.bx)


def test_the_separator_is_the_free_frame_nearest_the_middle(monkeypatch):
    """Outside every grasp's segment (first to last ternary edge, gaps in its edges included),
    within the chain's middle half, and only from ``SPLIT_FRAMES`` frames on."""
    from demo2robot.correct import solver

    def cut(n, *segments):
        frames = np.concatenate([np.asarray(s, np.intp) for s in segments] or [np.zeros(0, int)])
        labels = np.concatenate(
            [np.full(len(s), i, np.intp) for i, s in enumerate(segments)] or [np.zeros(0, int)]
        )
        return solver._separator(n, frames.astype(np.intp), labels, len(segments))

    assert cut(100) is None  # shorter than SPLIT_FRAMES
    monkeypatch.setattr(solver, "SPLIT_FRAMES", 2)
    assert cut(100) == 50
    assert cut(100, range(40, 56)) == 56  # 39 and 56 are free: 56 is nearer 50
    assert cut(100, [44, 47, 62]) == 43  # 44 .. 62 taken, the gaps between its edges too
    assert cut(100, range(20, 80)) is None  # the middle half is taken
    assert cut(5) is None  # two frames on either side at least: too short


@needs_compiler
def test_auto_takes_the_compiled_kernels_from_compiled_frames_on(monkeypatch):
    """The choice depends on the chain's length only (the same sums in any process); where the
    kernels cannot be compiled ahead of time, numba's just-in-time ones serve."""
    from demo2robot import compiled
    from demo2robot.correct import arrays, solver

    frames = solver.COMPILED_FRAMES
    assert solver.kernels_for("auto", frames - 1) is arrays
    assert compiled.built(solver.kernels_for("auto", frames))
    assert solver.kernels_for("numpy", 10 * frames) is arrays
    assert solver.kernels_for("numba", 3).__name__ == "demo2robot.correct.kernels"
    monkeypatch.setattr(compiled, "load", lambda kernels, build=True: None)
    assert solver.kernels_for("compiled", 3).__name__ == "demo2robot.correct.kernels"
    with pytest.raises(ValueError, match="kernels"):
        SolverOptions(kernels="gpu")  # type: ignore[arg-type]
