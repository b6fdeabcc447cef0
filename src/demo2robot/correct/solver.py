"""Levenberg–Marquardt on SE(3) for the correction graph, in O(n) per iteration.

Unknowns are ordered frame by frame, block ``i = [dH_i, dO_i]`` (12 values), the grasps last.
Unary and ternary edges fill the diagonal blocks; binary edges couple block ``i`` to ``i + 1``,
and only hand to hand and object to object, so the frame part ``A`` of the normal equations is
banded with 17 sub-diagonals. The few grasp unknowns are eliminated by a Schur complement:

    [A  B] [x]   [a]
    [B' C] [g] = [c],   S = C - B' A^-1 B,  g = S^-1 (c - B' A^-1 a),  x = A^-1 (a - B g)

with ``A`` factored by a banded Cholesky (:func:`arrays.band_cholesky`). Grasp ``s``
couples only to its segment's frames, so its columns of ``L^-1 B`` are zero above the segment
and decay below it: they are followed only as far as they are non-zero.

A long chain is cut at a separator frame outside every segment: the frames above it and below
it are then independent given the separator, and each side is factored (the lower one in
reverse order) and solved on its own thread; the separator's hand and object join the grasps
in the Schur complement.

Levenberg–Marquardt damping (Marquardt's scaling of the diagonal) is added to the whole system
before the elimination. Residuals, the exact Jacobians, the gradient and the Gauss–Newton
blocks come from one pass over the edges, and the banded factor and its solves from the same
kernels: numpy's and LAPACK's (:mod:`demo2robot.correct.arrays`), or numba's compiled ones
(:mod:`demo2robot.correct.kernels`: ahead of time, :data:`demo2robot.compiled.CORRECTION`,
or just in time) where they pay (:func:`kernels_for`). After
``SolverOptions.fresh_steps`` accepted steps the factor is reused while the steps keep their
promise; the gradient stays exact, so this changes the way to the optimum, not the optimum.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import itertools
import logging
import math
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Executor, ThreadPoolExecutor
from dataclasses import dataclass, field
from types import ModuleType
from typing import Literal, TypeVar

import numpy as np
from numpy.typing import NDArray
from threadpoolctl import threadpool_limits

from demo2robot import compiled
from demo2robot.correct import arrays
from demo2robot.correct.problem import (
    ChainEdges,
    CorrectionProblem,
    GraspEdges,
    UnaryEdges,
)
from demo2robot.se3 import SE3
from demo2robot.threads import usable_cpus

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
G = TypeVar("G", bound=np.generic)
Item = TypeVar("Item")
Result = TypeVar("Result")

#: who computes the edges' terms and the banded factor (:attr:`SolverOptions.kernels`)
Kernels = Literal["auto", "numpy", "compiled", "numba"]

#: sub-diagonals of the frame block of the normal equations (see module docstring)
BANDWIDTH = 17
_BLOCK = 12


@dataclass(frozen=True)
class SolverOptions:
    """Options of the Levenberg–Marquardt solver.

    Attributes
    ----------
    max_iterations : int
        Upper bound on accepted plus rejected steps.
    relative_tolerance : float
        Stop when an accepted step lowers the cost by less than this fraction.
    absolute_tolerance : float
        Stop when the cost is below this.
    initial_lambda : float
        Initial damping (relative to the diagonal of the normal equations).
    lambda_factor : float
        Damping is divided by this after an accepted step and multiplied after a rejected one.
    min_diagonal : float
        Floor of the diagonal used for Marquardt's scaling.
    fresh_steps : int
        The normal matrix is built and factored anew for the first ``fresh_steps`` accepted
        steps; after that its factor is reused while the steps decrease the cost by at least
        half the predicted amount (the gradient is always exact).
    threads : int or None
        Threads that accumulate the edges side by side; None: one per CPU this process may
        use. The answer does not depend on it (the work is cut into the same parts either
        way); set 1 where processes already fill the CPUs (a cluster).
    kernels : {"auto", "numpy", "compiled", "numba"}
        Who computes the edges' terms and the banded factor: numpy and LAPACK
        (:mod:`demo2robot.correct.arrays`), or numba's compiled kernels
        (:mod:`demo2robot.correct.kernels`), 2.5-3 times faster per solve on 2 cores: ahead of
        time (``"compiled"``: imported in milliseconds, built once per machine on first use) or
        just in time (``"numba"``: 0.6-1.2 s to import and load in each process). ``"auto"``
        (:func:`kernels_for`) takes the compiled ones for chains long enough to be worth their
        build. numpy's answers and numba's agree to rounding.
    """

    max_iterations: int = 50
    relative_tolerance: float = 1e-10
    absolute_tolerance: float = 1e-12
    initial_lambda: float = 1e-9
    lambda_factor: float = 10.0
    min_diagonal: float = 1e-6
    fresh_steps: int = 2
    threads: int | None = None
    kernels: Kernels = "auto"

    def __post_init__(self) -> None:
        if self.threads is not None and self.threads < 1:
            raise ValueError(f"threads must be at least 1, got {self.threads}")
        if self.kernels not in ("auto", "numpy", "compiled", "numba"):
            raise ValueError(
                f"kernels must be auto, numpy, compiled or numba, got {self.kernels!r}"
            )


@dataclass(frozen=True)
class SolverSummary:
    """What the solver did.

    Attributes
    ----------
    iterations : int
        Linear systems solved (steps accepted, rejected, and the last one whose predicted
        decrease was below the tolerance).
    accepted : int
        Steps accepted.
    initial_cost, final_cost : float
        ``1/2 sum |L e|^2`` before and after.
    converged : bool
        A tolerance was met (rather than ``max_iterations``).
    seconds : float
        Wall time of the solve.
    costs : tuple of float
        Cost after each accepted step, starting with the initial one; with a robust kernel
        (``reweight``) also the cost under the new weights wherever they changed, so that
        the costs before and after such an entry are of different objectives.
    """

    iterations: int
    accepted: int
    initial_cost: float
    final_cost: float
    converged: bool
    seconds: float
    costs: tuple[float, ...] = field(repr=False, default=())

    def __str__(self) -> str:
        state = "converged" if self.converged else "stopped at max_iterations"
        return (
            f"LM: {self.iterations} iterations ({self.accepted} accepted), cost "
            f"{self.initial_cost:.6g} -> {self.final_cost:.6g}, {state}, {self.seconds:.3f} s"
        )


@dataclass(frozen=True, eq=False)
class State:
    """Vertex values: hand and object poses (n each) and grasps (k)."""

    hand: SE3
    obj: SE3
    grasp: SE3


@dataclass(frozen=True, eq=False)
class _Edges:
    """All edges of a problem as the contiguous arrays of :func:`arrays.accumulate`, and the
    kernels that take them (:mod:`demo2robot.correct.arrays` or
    :mod:`demo2robot.correct.kernels`).

    Vertices are numbered ``0 .. n-1`` for the hand poses and ``n .. 2n-1`` for the object
    poses; grasps separately. Measurements are stored inverted, ``Z^-1``. Each kind of edge is
    stored in the order of its (first) frame, so that the edges of a run of frames are a slice
    (:func:`_parts`); ``u_order`` is the problem's order of the unary edges (hand, then object)
    as stored: stored edge ``i`` is the problem's ``u_order[i]``.
    """

    n: int
    k: int
    u_vertex: NDArray[np.intp]  # (mu,) vertex of each unary edge
    u_R: FloatArray  # (mu, 3, 3)
    u_t: FloatArray  # (mu, 3)
    u_L: FloatArray  # (mu, 6, 6)
    b_vertex: NDArray[np.intp]  # (mb,) first vertex of each binary edge; the second is next
    b_R: FloatArray
    b_t: FloatArray
    b_L: FloatArray
    g_frame: NDArray[np.intp]  # (mg,) frame of each ternary edge
    g_segment: NDArray[np.intp]
    g_L: FloatArray
    g_first: tuple[int, ...]  # first frame of each grasp's edges
    u_order: NDArray[np.intp]
    parts: tuple[_Part, ...]  # the frames in runs, each accumulated on its own
    cut: int | None  # the separator frame of a long chain (:func:`_separator`)
    kernels: ModuleType


def _contiguous(a: NDArray[np.float64]) -> FloatArray:
    return np.ascontiguousarray(a, dtype=np.float64)


def _indices(a: NDArray[np.integer]) -> NDArray[np.intp]:
    return np.ascontiguousarray(a, dtype=np.intp)


#: frames per part of the accumulation: parts are accumulated side by side on threads, and
#: the same problem is cut into the same parts on every machine (so the same sums are formed)
PART_FRAMES = 2048


@dataclass(frozen=True)
class _Part:
    """The edges of a run of frames ``[lo, hi)`` as slices of :class:`_Edges`' arrays.

    ``binary`` holds the binary edges between two frames of the run; ``boundary`` those from
    its last frame to the next run's first, which write into both runs' rows and are therefore
    accumulated after all parts.
    """

    lo: int
    hi: int
    unary: slice
    binary: slice
    ternary: slice
    boundary: slice


def _parts(
    n: int, u_frame: NDArray[np.intp], b_frame: NDArray[np.intp], g_frame: NDArray[np.intp]
) -> tuple[_Part, ...]:
    """Runs of about ``PART_FRAMES`` frames (one run below ``2 PART_FRAMES``); the edge
    frames are sorted."""
    count = max(1, n // PART_FRAMES)
    cuts = [round(i * n / count) for i in range(count + 1)]

    def at(frames: NDArray[np.intp], f: int) -> int:
        return int(np.searchsorted(frames, f))

    out = []
    for lo, hi in itertools.pairwise(cuts):
        last = hi == n
        out.append(
            _Part(
                lo=lo,
                hi=hi,
                unary=slice(at(u_frame, lo), at(u_frame, hi)),
                binary=slice(at(b_frame, lo), at(b_frame, hi if last else hi - 1)),
                ternary=slice(at(g_frame, lo), at(g_frame, hi)),
                boundary=slice(at(b_frame, hi - 1), at(b_frame, hi)) if not last else slice(0, 0),
            )
        )
    return tuple(out)


def _merged(a: NDArray[G], b: NDArray[G], where: NDArray[np.intp]) -> NDArray[G]:
    """``a`` and ``b`` in one contiguous array, row ``i`` of ``[a, b]`` at ``where[i]``."""
    out = np.empty((len(where), *a.shape[1:]), dtype=np.result_type(a, b))
    out[where[: len(a)]] = a
    out[where[len(a) :]] = b
    return out


def _prepare(problem: CorrectionProblem, kernels: ModuleType) -> _Edges:
    n, k = problem.n_frames, problem.n_grasps
    hp, op = problem.hand_prior, problem.object_prior
    hs, os_ = problem.hand_smooth, problem.object_smooth
    ge = problem.grasp_edges
    # unary edges by frame (the hand's first where both are observed); binary edges of frame i
    # at 2 i (hand) and 2 i + 1 (object); ternary edges by frame
    u_order = _indices(np.argsort(np.concatenate([hp.index, op.index]), kind="stable"))
    u_where = np.empty_like(u_order)
    u_where[u_order] = np.arange(len(u_order))
    chain = np.arange(max(n - 1, 0))
    b_where = np.concatenate([2 * chain, 2 * chain + 1])
    u_inv = SE3(
        _merged(hp.measurement.rotation, op.measurement.rotation, u_where),
        _merged(hp.measurement.translation, op.measurement.translation, u_where),
    ).inv()
    b_inv = SE3(
        _merged(hs.measurement.rotation, os_.measurement.rotation, b_where),
        _merged(hs.measurement.translation, os_.measurement.translation, b_where),
    ).inv()
    g_order = np.argsort(ge.index, kind="stable")
    u_vertex = _indices(_merged(hp.index, n + op.index, u_where))
    g_frame = _indices(ge.index[g_order])
    return _Edges(
        n=n,
        k=k,
        u_vertex=u_vertex,
        u_R=_contiguous(u_inv.rotation),
        u_t=_contiguous(u_inv.translation),
        u_L=_contiguous(_merged(hp.sqrt_info, op.sqrt_info, u_where)),
        b_vertex=_indices(_merged(chain, n + chain, b_where)),
        b_R=_contiguous(b_inv.rotation),
        b_t=_contiguous(b_inv.translation),
        b_L=_contiguous(_merged(hs.sqrt_info, os_.sqrt_info, b_where)),
        g_frame=g_frame,
        g_segment=_indices(ge.segment[g_order]),
        g_L=_contiguous(ge.sqrt_info[g_order]),
        g_first=tuple(int(ge.index[ge.segment == s].min()) for s in range(k)),
        u_order=u_order,
        parts=_parts(
            n, np.where(u_vertex >= n, u_vertex - n, u_vertex), np.repeat(chain, 2), g_frame
        ),
        cut=_separator(n, g_frame, ge.segment[g_order], k),
        kernels=kernels,
    )


@dataclass(frozen=True, eq=False)
class _Vertices:
    """Vertex values as the kernels take them: hands then objects (2n), and the grasps (k)."""

    XR: FloatArray
    Xt: FloatArray
    GR: FloatArray
    Gt: FloatArray

    @classmethod
    def of(cls, state: State) -> _Vertices:
        X = SE3.concatenate([state.hand, state.obj])
        return cls(
            _contiguous(X.rotation),
            _contiguous(X.translation),
            _contiguous(state.grasp.rotation).reshape(-1, 3, 3),
            _contiguous(state.grasp.translation).reshape(-1, 3),
        )

    def state(self) -> State:
        n = len(self.XR) // 2
        return State(
            SE3(self.XR[:n], self.Xt[:n]), SE3(self.XR[n:], self.Xt[n:]), SE3(self.GR, self.Gt)
        )

    def retract(self, dx: FloatArray, dg: FloatArray, kernels: ModuleType) -> _Vertices:
        """``X . Exp(delta)`` for every vertex; ``dx`` is (n, 12) ``[hand, object]``, ``dg``
        (k, 6)."""
        XR, Xt = np.empty_like(self.XR), np.empty_like(self.Xt)
        kernels.retract(self.XR, self.Xt, _contiguous(_per_vertex(dx)), XR, Xt)
        GR, Gt = np.empty_like(self.GR), np.empty_like(self.Gt)
        kernels.retract(self.GR, self.Gt, _contiguous(dg).reshape(-1, 6), GR, Gt)
        return _Vertices(XR, Xt, GR, Gt)


def _map(
    pool: Executor | None, fn: Callable[[Item], Result], items: Iterable[Item]
) -> list[Result]:
    """``[fn(x) for x in items]``, on ``pool``'s threads where there is one and more than one
    item."""
    items = list(items)
    if pool is None or len(items) < 2:
        return [fn(x) for x in items]
    return list(pool.map(fn, items))


@dataclass(eq=False)
class _Linearization:
    """Cost and gradient at one state and, when built with the normal matrix, its blocks.

    ``band`` (12 n, 18) holds the frame block ``A`` of ``J'J`` as ``band[j, d] = A[j + d, j]``;
    ``B`` the frame-grasp block of each ternary edge, rows ``[hand, object]`` of its frame;
    ``C`` the grasp blocks.
    """

    cost: float
    bx: FloatArray  # (n, 12) gradient J'r per frame, [hand, object]
    bg: FloatArray  # (k, 6)
    band: FloatArray | None = None  # (12 n, 18)
    B: FloatArray | None = None  # (mg, 12, 6)
    C: FloatArray | None = None  # (k, 6, 6)


def _zeros(shape: tuple[int, ...]) -> FloatArray:
    """Zeros written out rather than ``np.zeros``: the kernels' scattered first writes into
    lazily zeroed pages cost several times the kernel itself (measured on this VM)."""
    out = np.empty(shape)
    out.fill(0.0)
    return out


def _accumulate(
    edges: _Edges,
    V: _Vertices,
    mode: int,
    pool: Executor | None = None,
    reuse: FloatArray | None = None,
) -> _Linearization:
    """One pass of the kernels' ``accumulate`` (:func:`arrays.accumulate`) over all edges,
    part by part (:class:`_Part`), on ``pool``'s threads when given: the parts write into
    disjoint rows of the gradient and the band, each into its own grasp blocks (summed after);
    the binary edges between parts follow. ``reuse``: a band that is not needed any more, to
    hold the new one (its memory is touched already, and two bands of a long demonstration are
    hundreds of MB). The kernels overwrite each part's rows of the band themselves."""
    n, k, mg = edges.n, edges.k, len(edges.g_frame)
    normal = mode == arrays.NORMAL
    kernels = edges.kernels
    bx = _zeros((n, _BLOCK))
    shape = (n * _BLOCK, BANDWIDTH + 1) if normal else (0, BANDWIDTH + 1)
    band = reuse if reuse is not None and normal and reuse.shape == shape else np.empty(shape)
    B = _zeros((mg if normal else 0, _BLOCK, 6))
    parts = edges.parts
    bg = _zeros((len(parts), k, 6))
    C = _zeros((len(parts), k if normal else 0, 6, 6))
    empty = slice(0, 0)

    def run(p: int, unary: slice, binary: slice, ternary: slice, lo: int, hi: int) -> float:
        return float(
            kernels.accumulate(
                V.XR,
                V.Xt,
                V.GR,
                V.Gt,
                edges.u_vertex[unary],
                edges.u_R[unary],
                edges.u_t[unary],
                edges.u_L[unary],
                edges.b_vertex[binary],
                edges.b_R[binary],
                edges.b_t[binary],
                edges.b_L[binary],
                edges.g_frame[ternary],
                edges.g_segment[ternary],
                edges.g_L[ternary],
                mode,
                bx,
                bg[p],
                band,
                B[ternary] if normal else B,
                C[p],
                lo,
                hi,
            )
        )

    jobs = [(p, q.unary, q.binary, q.ternary, q.lo, q.hi) for p, q in enumerate(parts)]
    costs = _map(pool, lambda job: run(*job), jobs)
    costs += [run(0, empty, q.boundary, empty, 0, 0) for q in parts[:-1]]
    cost = math.fsum(costs)
    if normal:
        return _Linearization(cost, bx, bg.sum(axis=0), band, B, C.sum(axis=0))
    return _Linearization(cost, bx, bg.sum(axis=0))


def evaluate_cost(problem: CorrectionProblem, state: State, kernels: Kernels = "auto") -> float:
    """``1/2 sum |L e|^2`` over all edges."""
    edges = _prepare(problem, kernels_for(kernels, problem.n_frames))
    return _accumulate(edges, _Vertices.of(state), arrays.COST).cost


def linearize(
    problem: CorrectionProblem, state: State, kernels: Kernels = "auto"
) -> _Linearization:
    """Cost, exact gradient and Gauss–Newton normal matrix ``J'J`` at ``state``."""
    edges = _prepare(problem, kernels_for(kernels, problem.n_frames))
    return _accumulate(edges, _Vertices.of(state), arrays.NORMAL)


def _per_vertex(x: FloatArray) -> FloatArray:
    """Frame rows (n, 12) ``[hand, object]`` as vertex rows (2n, 6), hands then objects."""
    return np.concatenate([x[:, :6], x[:, 6:]])


#: a Schur column's tail is dropped once its last rows fall below this fraction of its peak
_TAIL_TOLERANCE = 1e-17

#: from this many frames on, the frames are cut at a separator frame near the middle and the
#: two sides factored and solved side by side (:class:`_Side`); like the parts, the cut
#: depends on the problem only, so the answer does not depend on the threads
SPLIT_FRAMES = 4096


def _forward_local(kernels: ModuleType, L: FloatArray, rhs: FloatArray, r0: int) -> FloatArray:
    """Solve ``L y = b`` for ``b`` zero outside rows ``[r0, r0 + len(rhs))``.

    ``y`` is zero above ``r0``; below the support of ``b`` it follows the homogeneous
    recurrence of the factor, which decays along the chain wherever there are observations. It
    is followed until its last ``BANDWIDTH`` rows are below ``_TAIL_TOLERANCE`` of its peak
    (contributions under double precision), or to the end. Returns ``y`` from row ``r0`` on, as
    far as computed.
    """
    out = np.empty((L.shape[0] - r0, rhs.shape[1]))  # pages are touched only as far as used
    rows = kernels.band_forward(L[r0:], np.ascontiguousarray(rhs), out, _TAIL_TOLERANCE)
    return out[:rows].copy()


@dataclass(eq=False)
class _Side:
    """The banded Cholesky factor of a run of frame unknowns, rows ``[lo, hi)``: all of them, or
    one side of the separator. The side below it is factored in reverse order (its last row
    first), so that its coupling to the separator, like the top side's, sits in its last rows
    and does not spread through the factor.

    ``L`` (hi - lo, 18) is the factor's band, a view of the normal matrix's band (factored in
    place); ``pieces`` the columns of ``L^-1 B`` of the Schur blocks this side couples to, as
    ``(block, first row in the side's order, rows)``.
    """

    lo: int
    hi: int
    reverse: bool
    L: FloatArray
    kernels: ModuleType
    pieces: list[tuple[int, int, FloatArray]] = field(default_factory=list)

    def rows(self, b: FloatArray) -> FloatArray:
        """Rows ``[lo, hi)`` of ``b`` (frame unknowns, flat) in the side's order."""
        part = b[self.lo : self.hi]
        return np.ascontiguousarray(part[::-1] if self.reverse else part)

    def local(self, rows: FloatArray, r0: int) -> tuple[int, FloatArray]:
        """Rows of a right-hand side given from frame unknown ``r0`` on, in the side's order:
        ``(first row, rows)``."""
        if not self.reverse:
            return r0 - self.lo, rows
        return self.hi - r0 - len(rows), rows[::-1]

    def forward(self, b: FloatArray) -> FloatArray:
        """``w = L^-1 b`` for the side's rows of ``b``."""
        w = np.empty((self.L.shape[0], 1))
        self.kernels.band_forward(self.L, self.rows(b).reshape(-1, 1), w, 0.0)
        return w[:, 0]

    def backward(self, w: FloatArray, out: FloatArray) -> None:
        """``x = L^-T w`` into the side's rows of ``out`` (in the unknowns' order)."""
        self.kernels.band_backward(self.L, w)
        out[self.lo : self.hi] = w[::-1] if self.reverse else w


def _separator(
    n: int, g_frame: NDArray[np.intp], g_segment: NDArray[np.intp], k: int
) -> int | None:
    """The frame that cuts a chain of ``n`` frames into two sides, or None for one: the frame
    outside every grasp's segment (its first to its last ternary edge) nearest the middle,
    within the middle half. At such a frame the hand and the object are not coupled, so that
    its two 6-blocks are eliminated like grasps."""
    if n < SPLIT_FRAMES:
        return None
    inside = np.zeros(n + 1, np.intp)
    for s in range(k):
        frames = g_frame[g_segment == s]
        inside[frames.min()] += 1
        inside[frames.max() + 1] -= 1
    free = np.cumsum(inside[:n]) == 0
    # two frames at least on either side: the separator's couplings reach 17 rows into each
    lo, hi = max(n // 4, 2), min(n - n // 4, n - 3)
    candidates = np.flatnonzero(free[lo:hi]) + lo
    if len(candidates) == 0:
        return None
    return int(candidates[np.argmin(np.abs(candidates - n // 2))])


@dataclass(eq=False)
class _Factor:
    """The damped normal matrix, factored: banded Cholesky factors of the frame unknowns (one,
    or the two sides of a separator frame) and the Schur complement of the rest.

    The Schur blocks (6 unknowns each) are the grasps and, with a separator, its hand and its
    object; block ``p`` is grasp ``grasp[p]`` or, where that is -1, the frame unknowns from
    row ``row[p]``. With ``A = L L'`` per side and ``W = L^-1 B``: ``S = C - W'W``; for a
    gradient ``(a, c)`` the blocks' step is ``g = S^-1 (-c - W' w)`` with ``w = -L^-1 a``, and
    ``x = L^-T (w - W g)``. ``S`` is stored as a band, the blocks in the order of their
    position along the chain (see :func:`_schur`).
    """

    n: int
    band: FloatArray  # (12 n, 18) the band the sides were factored in
    sides: list[_Side]
    grasp: NDArray[np.intp]  # (blocks,)
    row: NDArray[np.intp]  # (blocks,)
    S_factor: FloatArray | None  # (6 blocks, kd + 1) the band of the Cholesky factor of S
    kernels: ModuleType
    pool: Executor | None = None

    def _each(self, fn: Callable[[int], Result]) -> list[Result]:
        """``fn`` of each side's index, the sides side by side on the pool's threads."""
        return _map(self.pool, fn, range(len(self.sides)))

    def solve(self, bx: FloatArray, bg: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The step ``-(J'J + damping)^-1 (bx, bg)``: dx (n, 12), dg (k, 6)."""
        a = -bx.reshape(-1)
        ws = self._each(lambda i: self.sides[i].forward(a))
        x = np.empty(self.n * _BLOCK)
        if self.S_factor is None:
            self._each(lambda i: self.sides[i].backward(ws[i], x))
            return x.reshape(self.n, _BLOCK), np.zeros((0, 6))
        rhs = np.empty((len(self.grasp), 6))
        is_grasp = self.grasp >= 0
        rhs[is_grasp] = -bg[self.grasp[is_grasp]]
        separator = np.flatnonzero(~is_grasp).tolist()
        for p in separator:
            rhs[p] = a[self.row[p] : self.row[p] + 6]
        for side, w in zip(self.sides, ws, strict=True):
            for p, r0, Wp in side.pieces:
                rhs[p] -= Wp.T @ w[r0 : r0 + len(Wp)]
        y = np.empty((rhs.size, 1))
        self.kernels.band_forward(self.S_factor, rhs.reshape(-1, 1), y, 0.0)
        self.kernels.band_backward(self.S_factor, y[:, 0])
        g = y.reshape(-1, 6)
        for side, w in zip(self.sides, ws, strict=True):
            for p, r0, Wp in side.pieces:
                w[r0 : r0 + len(Wp)] -= Wp @ g[p]
        self._each(lambda i: self.sides[i].backward(ws[i], x))
        for p in separator:
            x[self.row[p] : self.row[p] + 6] = g[p]
        dg = np.empty((len(bg), 6))
        dg[self.grasp[is_grasp]] = g[is_grasp]
        return x.reshape(self.n, _BLOCK), dg


def _factorize(
    edges: _Edges,
    lin: _Linearization,
    lam: float,
    min_diagonal: float,
    consume: bool = False,
    pool: Executor | None = None,
) -> _Factor:
    """Factor ``J'J + lam diag(J'J)`` (Marquardt's damping, floored at ``min_diagonal``).

    With ``consume`` the band of ``lin`` is factored in place (saving a copy of 18 x 12 n
    values) and dropped from ``lin``. Long chains are cut at a separator frame
    (:func:`_separator`); its two sides are factored on ``pool``'s threads.

    Grasp ``s``'s columns of ``B`` are zero outside its segment, so its columns of ``W`` are
    zero above the segment and decay below it (:func:`_forward_local`): the elimination costs
    O(n) plus a decay length per grasp, however many grasps there are. The separator's columns
    sit in the last rows of each side.

    Raises
    ------
    numpy.linalg.LinAlgError
        If the damped system is not positive definite.
    """
    n, k = edges.n, edges.k
    if lin.band is None or lin.B is None or lin.C is None:
        raise ValueError("the linearization has no normal matrix")
    B = lin.B
    band = lin.band if consume else lin.band.copy()
    if consume:
        lin.band = None
    N = n * _BLOCK
    cut = edges.cut
    kernels = edges.kernels
    grasps = [(int(edges.g_first[s]), s) for s in range(k)]  # (first frame, grasp)
    if cut is None:
        sides = [_Side(0, N, False, band, kernels)]
        C = lin.C
        blocks = [(first * _BLOCK, s, -1) for first, s in grasps]  # (position, grasp, row)
    else:
        r = cut * _BLOCK
        # the separator's rows of A: its diagonal blocks and its couplings to the rows above
        # (in the rows above, as band[j, d] = A[j + d, j]) and below (in its own rows)
        up = np.zeros((BANDWIDTH, _BLOCK))
        for j in range(r - BANDWIDTH, r):
            d = np.arange(r - j, min(BANDWIDTH, r - j + _BLOCK - 1) + 1)
            up[j - (r - BANDWIDTH), d - (r - j)] = band[j, d]
        down = np.zeros((BANDWIDTH, _BLOCK))
        for c in range(_BLOCK):
            d = np.arange(_BLOCK - c, BANDWIDTH + 1)
            down[c + d - _BLOCK, c] = band[r + c, d]
        own = np.zeros((_BLOCK, _BLOCK))
        for e in range(_BLOCK):
            own[np.arange(e, _BLOCK), np.arange(_BLOCK - e)] = band[r : r + _BLOCK - e, e]
        own = np.tril(own) + np.tril(own, -1).T
        C = np.concatenate([lin.C, [own[:6, :6], own[6:, 6:]]])
        sides = [
            _Side(0, r, False, band[:r], kernels),
            _Side(r + _BLOCK, N, True, band[r + _BLOCK :], kernels),
        ]
        blocks = [(first * _BLOCK, s, -1) for first, s in grasps]
        blocks += [(r, k, r), (r + 6, k + 1, r + 6)]  # the separator's hand and object
    order = sorted(range(len(blocks)), key=lambda p: blocks[p][0])
    rank = np.empty(len(blocks), np.intp)
    rank[order] = np.arange(len(blocks))

    def factor(side: _Side) -> None:
        if side.reverse:
            kernels.band_reverse(side.L)
        info = kernels.band_cholesky(side.L, lam, min_diagonal)
        if info != 0:
            row = side.hi - info if side.reverse else side.lo + info
            raise np.linalg.LinAlgError(f"normal equations not positive definite (row {row})")
        for s in range(k):
            sel = edges.g_segment == s
            frames = edges.g_frame[sel]
            first, last = edges.g_first[s], int(frames.max())
            if first * _BLOCK < side.lo or last * _BLOCK >= side.hi:
                continue
            rows = np.zeros((last + 1 - first, _BLOCK, 6))
            rows[frames - first] = B[sel]
            r0, local = side.local(rows.reshape(-1, 6), first * _BLOCK)
            side.pieces.append((int(rank[s]), r0, _forward_local(kernels, side.L, local, r0)))
        if cut is not None:
            at = up if not side.reverse else down
            r0, local = side.local(at, r - BANDWIDTH if not side.reverse else r + _BLOCK)
            Wsep = _forward_local(kernels, side.L, local, r0)
            side.pieces.append((int(rank[k]), r0, Wsep[:, :6].copy()))
            side.pieces.append((int(rank[k + 1]), r0, Wsep[:, 6:].copy()))

    _map(pool, factor, sides)
    grasp = np.array([blocks[p][1] if blocks[p][2] < 0 else -1 for p in order], np.intp)
    row = np.array([blocks[p][2] for p in order], np.intp)
    if len(blocks) == 0:
        return _Factor(n, band, sides, grasp, row, None, kernels, pool)
    C = C[order]
    C = C + lam * np.maximum(np.einsum("kii->ki", C), min_diagonal)[:, :, None] * np.eye(6)
    S = _schur(sides, C)
    info = kernels.band_cholesky(S, 0.0, 0.0)
    if info != 0:
        raise np.linalg.LinAlgError(f"Schur complement not positive definite (row {info})")
    return _Factor(n, band, sides, grasp, row, S, kernels, pool)


#: (row, column) of the 36 entries of a 6 x 6 block, and the lower triangle's 21
_A, _B = (a.ravel() for a in np.meshgrid(np.arange(6), np.arange(6), indexing="ij"))
_LOWER = _A >= _B


def _schur(sides: list[_Side], C: FloatArray) -> FloatArray:
    """The Schur complement ``S = C - W'W`` of the blocks (``C`` in their order) as a band,
    in the storage of :func:`arrays.band_cholesky`.

    Two blocks are coupled only where their columns of ``W`` overlap in a side, and a block's
    columns run from its first row there to where they have decayed: in the order of their
    positions along the chain only neighbouring blocks overlap, so that ``S`` is block banded,
    however many grasps.
    """
    couplings: dict[tuple[int, int], FloatArray] = {}
    diagonal = C.copy()
    for side in sides:
        pieces = side.pieces
        lo = np.array([r0 for _, r0, _ in pieces])
        hi = lo + np.array([len(W) for _, _, W in pieces])
        for p, _, Wp in pieces:
            diagonal[p] -= Wp.T @ Wp
        # pairs of pieces whose rows overlap
        overlap = (lo[None, :] < hi[:, None]) & (lo[:, None] < hi[None, :])
        a_idx, b_idx = np.nonzero(np.triu(overlap, 1))
        for a, b in zip(a_idx.tolist(), b_idx.tolist(), strict=True):
            (p, _, Wp), (q, _, Wq) = pieces[a], pieces[b]
            if p < q:
                (p, Wp, a), (q, Wq, b) = (q, Wq, b), (p, Wp, a)
            s, e = max(lo[a], lo[b]), min(hi[a], hi[b])
            block = Wp[s - lo[a] : e - lo[a]].T @ Wq[s - lo[b] : e - lo[b]]  # rows p, columns q
            couplings[p, q] = couplings.get((p, q), 0.0) + block
    width = max((p - q for p, q in couplings), default=0)
    S = np.zeros((6 * len(C), 6 * width + 6))
    for p in range(len(C)):
        S[6 * p + _B[_LOWER], (_A - _B)[_LOWER]] = diagonal[p][_A[_LOWER], _B[_LOWER]]
    for (p, q), block in couplings.items():
        S[6 * q + _B, 6 * (p - q) + _A - _B] = -block[_A, _B]
    return S


def solve_normal_equations(
    edges: _Edges, lin: _Linearization, lam: float, min_diagonal: float
) -> tuple[FloatArray, FloatArray]:
    """Solve the damped normal equations ``(J'J + lam diag(J'J)) d = -J'r``.

    Returns
    -------
    dx : ndarray, shape (n, 12)
    dg : ndarray, shape (k, 6)
    """
    return _factorize(edges, lin, lam, min_diagonal).solve(lin.bx, lin.bg)


@functools.cache
def compile_kernels() -> float:
    """Import numba's kernels (:mod:`demo2robot.correct.kernels`) and compile them (or load
    them from numba's cache), once per process, on a three-frame graph with one grasp.
    :func:`solve` calls it before its clock starts where it takes them (:func:`kernels_for`),
    so that its summary times the solve; returns the seconds it took."""
    t0 = time.perf_counter()
    from demo2robot.correct import kernels

    X = SE3.exp(np.full((3, 6), 0.01))
    info = np.broadcast_to(np.eye(6), (3, 6, 6)).copy()
    frames = np.arange(3)
    problem = CorrectionProblem(
        hand=X,
        obj=SE3.identity(3),
        grasp=SE3.identity(1),
        hand_prior=UnaryEdges(frames, SE3.identity(3), info),
        object_prior=UnaryEdges(frames, SE3.identity(3), info),
        hand_smooth=ChainEdges(SE3.identity(2), info[:2]),
        object_smooth=ChainEdges(SE3.identity(2), info[:2]),
        grasp_edges=GraspEdges(frames, np.zeros(3, np.intp), info),
    )
    edges = _prepare(problem, kernels)
    V = _Vertices.of(State(problem.hand, problem.obj, problem.grasp))
    _accumulate(edges, V, arrays.COST)
    _accumulate(edges, V, arrays.GRADIENT)
    lin = _accumulate(edges, V, arrays.NORMAL)
    dx, dg = _factorize(edges, lin, 0.0, 1e-6, consume=True).solve(lin.bx, lin.bg)
    V.retract(dx, dg, kernels)
    kernels.band_reverse(np.zeros((2, BANDWIDTH + 1)))  # used by long chains' lower sides
    seconds = time.perf_counter() - t0
    # over a second means compiled rather than loaded: worth saying, it happens once
    log.log(
        logging.INFO if seconds > 1.0 else logging.DEBUG,
        "correction kernels ready in %.2f s",
        seconds,
    )
    return seconds


#: from this many frames on, ``kernels="auto"`` takes the compiled kernels (see
#: :func:`kernels_for`): from where they shorten a robust correction by more than 0.1 s
#: (``benchmarks/bench_kernels.py``: between 2 000 and 3 500 frames on 2 cores, where they are
#: 2.4-3 times faster per solve and import in 4 ms)
COMPILED_FRAMES = 3_000


def kernels_for(choice: Kernels, n_frames: int) -> ModuleType:
    """The kernels a solve of ``n_frames`` frames takes (:attr:`SolverOptions.kernels`), loaded.

    * ``"numpy"``: :mod:`demo2robot.correct.arrays`.
    * ``"compiled"``: numba's kernels compiled ahead of time
      (:data:`demo2robot.compiled.CORRECTION`, built on their first use, 10-20 s once), or
      numba's just-in-time ones where they cannot be built: the same sums.
    * ``"numba"``: numba's just-in-time kernels (:mod:`demo2robot.correct.kernels`), which
      take 0.6-1.2 s to load in each process.
    * ``"auto"``: the compiled ones from :data:`COMPILED_FRAMES` frames on, numpy's below. They
      are 2.5-3 times faster per solve and load in milliseconds, but their first use on a
      machine builds them: a short chain, whose solve they would shorten by less than 0.1 s,
      does not wait for that. The choice depends on the problem only, not on what this process
      has loaded before, so that a problem is solved with the same sums in any process (numpy's
      and numba's answers differ by rounding).
    """
    if choice == "auto":
        choice = "compiled" if n_frames >= COMPILED_FRAMES else "numpy"
    if choice == "numpy":
        return arrays
    if choice == "compiled":
        module = compiled.load(compiled.CORRECTION)
        if module is not None:
            return module
    compile_kernels()
    from demo2robot.correct import kernels  # imported (and loaded) by compile_kernels

    return kernels


#: ``reweight(errors)``: new weights of the unary edges (hand edges, then object edges) from
#: their errors ``Log(Z^-1 X)`` (m, 6) in that order, or None when they have not changed
Reweight = Callable[[FloatArray], "FloatArray | None"]


def solve(
    problem: CorrectionProblem,
    options: SolverOptions | None = None,
    reweight: Reweight | None = None,
) -> tuple[State, SolverSummary]:
    """Minimise the graph's cost by Levenberg–Marquardt, starting at its initial values.

    Parameters
    ----------
    problem : CorrectionProblem
    options : SolverOptions, optional
    reweight : callable, optional
        Iteratively reweighted least squares (a robust kernel,
        :mod:`demo2robot.correct.robust`): after every accepted step it is given the unary
        edges' errors there and may return new weights of the unary edges, which scale their
        information from then on; the solve converges only at a step after which the weights
        stay.

    Returns
    -------
    state : State
        The optimum.
    summary : SolverSummary
    """
    opt = options or SolverOptions()
    kernels = kernels_for(opt.kernels, problem.n_frames)  # loaded before the clock starts
    log.debug(
        "LM on %d frames with the %s kernels (kernels=%s, COMPILED_FRAMES %d)",
        problem.n_frames,
        "numpy" if kernels is arrays else "compiled" if compiled.built(kernels) else "numba",
        opt.kernels,
        COMPILED_FRAMES,
    )
    # numpy's few products here are small; OpenBLAS's threads would spin after each, taking
    # the CPUs from the solver's own threads (measured: 0.36-0.43 s instead of 0.29 s at 10 000
    # frames on 2 cores, with twice the CPU time)
    with _threads(opt.threads) as pool, threadpool_limits(limits=1, user_api="blas"):
        return _solve(problem, opt, reweight, pool, kernels)


@contextlib.contextmanager
def _threads(threads: int | None) -> Iterator[Executor | None]:
    """A pool of ``threads`` threads (None: one per usable CPU), or None for one thread."""
    count = threads or usable_cpus()
    if count == 1:
        yield None
        return
    with ThreadPoolExecutor(max_workers=count, thread_name_prefix="demo2robot-lm") as pool:
        yield pool


def _solve(
    problem: CorrectionProblem,
    opt: SolverOptions,
    reweight: Reweight | None,
    pool: Executor | None,
    kernels: ModuleType,
) -> tuple[State, SolverSummary]:
    t0 = time.perf_counter()
    edges = _prepare(problem, kernels)
    base_L = edges.u_L

    def reweighted(X: _Vertices) -> _Edges | None:
        """The edges with the unary weights ``reweight`` gives at ``X``; None if unchanged."""
        if reweight is None:
            return None
        stored = np.empty((len(edges.u_vertex), 6))
        kernels.unary_errors(X.XR, X.Xt, edges.u_vertex, edges.u_R, edges.u_t, stored)
        errors = np.empty_like(stored)
        errors[edges.u_order] = stored  # in the problem's order
        w = reweight(errors)
        if w is None:
            return None
        w = w[edges.u_order]  # as the edges are stored
        return dataclasses.replace(edges, u_L=_contiguous(base_L * np.sqrt(w)[:, None, None]))

    V = _Vertices.of(State(problem.hand, problem.obj, problem.grasp))
    edges = reweighted(V) or edges  # the weights of the start (its values need not fit)
    lin = _accumulate(edges, V, arrays.NORMAL, pool)  # at V; the normal matrix only when fresh
    costs = [lin.cost]
    lam = opt.initial_lambda
    iterations = accepted = 0
    converged = lin.cost <= opt.absolute_tolerance
    factor: _Factor | None = None

    def spent() -> FloatArray | None:
        """The factor's band, for the next normal matrix to reuse: a normal matrix is built
        only where a fresh factor follows, so the old one is not needed any more."""
        nonlocal factor
        band, factor = (None, None) if factor is None else (factor.band, None)
        return band

    fresh = True  # factor the normal matrix at the current state
    settled = False  # the weights stayed at the last accepted step
    while not converged and iterations < opt.max_iterations:
        iterations += 1
        if fresh or factor is None:
            if lin.band is None:
                lin = _accumulate(edges, V, arrays.NORMAL, pool, spent())
            try:
                factor = _factorize(edges, lin, lam, opt.min_diagonal, consume=True, pool=pool)
            except np.linalg.LinAlgError:
                lam *= opt.lambda_factor
                log.debug("LM: system not positive definite, lambda -> %.3g", lam)
                continue
        refreshed = fresh
        dx, dg = factor.solve(lin.bx, lin.bg)
        # the quadratic model's decrease, -g'd/2 (exact for lambda -> 0): once it is below
        # the tolerance, the step is not worth evaluating
        predicted = -0.5 * (float(lin.bx.ravel() @ dx.ravel()) + float(lin.bg.ravel() @ dg.ravel()))
        if predicted <= opt.relative_tolerance * lin.cost:
            converged = True
            break
        Vc = V.retract(dx, dg, kernels)
        # most steps are accepted: the trial brings its gradient, and its normal matrix when
        # a fresh factor will follow in any case. Under a robust kernel it brings its cost
        # only while the weights still change (new weights would make its derivatives stale),
        # and never a normal matrix (its derivatives follow once its weights are known)
        if reweight is not None:
            mode = arrays.GRADIENT if settled else arrays.COST
        else:
            mode = arrays.NORMAL if accepted + 1 < opt.fresh_steps else arrays.GRADIENT
        trial = _accumulate(edges, Vc, mode, pool, spent() if mode == arrays.NORMAL else None)
        cost = trial.cost
        log.debug(
            "LM %d: cost %.9g -> %.9g (lambda %.3g, %s normal matrix)",
            iterations,
            lin.cost,
            cost,
            lam,
            "new" if refreshed else "reused",
        )
        if cost <= lin.cost:
            decrease = lin.cost - cost
            accepted += 1
            costs.append(cost)
            if refreshed:
                lam = max(lam / opt.lambda_factor, 1e-12)
            V, lin = Vc, trial
            changed = reweighted(V)
            settled = changed is None
            if changed is not None:  # the cost is another function now: linearise it here
                edges = changed
                old = lin.band if lin.band is not None else spent()
                lin = _accumulate(edges, V, arrays.NORMAL, pool, old)
                costs.append(lin.cost)
                fresh = True
                continue
            if decrease <= opt.relative_tolerance * costs[-2] or cost <= opt.absolute_tolerance:
                converged = True
                break
            # the normal matrix changes little near the optimum: reuse its factor while the
            # steps it gives keep their promise (the gradient stays exact, so does the optimum)
            fresh = accepted < opt.fresh_steps or decrease < 0.5 * predicted
            if mode == arrays.COST:  # the trial brought its cost only
                then = arrays.NORMAL if fresh else arrays.GRADIENT
                lin = _accumulate(edges, V, then, pool, spent() if fresh else None)
        elif not refreshed:
            fresh = True  # the reused factor failed: make a new one here
        else:
            if cost - lin.cost <= opt.relative_tolerance * lin.cost:
                converged = True  # a rounding-level increase: at the optimum to precision
                continue
            lam *= opt.lambda_factor
            if lam > 1e12:
                converged = True  # no further decrease possible: at the optimum to precision
    state = V.state()
    summary = SolverSummary(
        iterations=iterations,
        accepted=accepted,
        initial_cost=costs[0],
        final_cost=costs[-1],
        converged=converged,
        seconds=time.perf_counter() - t0,
        costs=tuple(costs),
    )
    log.info("%s", summary)
    return state, summary
