r"""The library backends: Clarabel with a persistent workspace, any qpsolvers backend.

They solve the QP of :mod:`wrappers.qp.problem` (the CBF-QP of chapter eq. 9.33,
the CLF-CBF QP of eq. 9.34) in the conic form the libraries take: with the
finite bounds only, ``A = [G; I_hi; -I_lo]`` and ``b = [h; hi; -lo]``::

    minimize_x   1/2 x^T diag(p) x + q^T x
    subject to   A x + s = b,   s >= 0

* ``"clarabel"`` (:class:`ClarabelQP`): the sparse CSC matrices keep a fixed
  pattern, so each call only updates ``q``, ``A`` and ``b`` and re-solves
  (about 20 us instead of the ~800 us of a fresh ``qpsolvers.solve_qp`` call);
* any other ``qpsolvers`` backend by name (:class:`QpsolversQP`, box as bounds).

Each reports ``"optimal"``, ``"infeasible"`` or ``"failed"`` (never raises);
:func:`wrappers.qp.solve` checks what they return.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from wrappers.qp.exact import ExactQP
from wrappers.qp.problem import Array, QPBackend, QPResult

__all__ = ["ClarabelQP", "QPSolver", "QpsolversQP", "available_backends", "make_qp_solver"]


class QPSolver:
    """A library QP backend; call it with the numbers of each instance.

    ``solver(p, q, G, h, lo, hi) -> QPResult``. Build with :func:`make_qp_solver`.
    """

    name: str = "base"

    def __call__(self, p: Any, q: Any, G: Any, h: Any, lo: Any, hi: Any) -> QPResult:
        """Solve one instance."""
        raise NotImplementedError


class ClarabelQP(QPSolver):
    """Clarabel with a persistent workspace (fixed sparsity pattern, data updates only).

    The constraint matrix ``A = [G; I_hi; -I_lo]`` (finite bounds only) is stored
    with its full dense pattern, explicit zeros kept, so every instance of the
    same shape is a pure data update (presolve and zero-dropping are off, as
    Clarabel requires for updates).
    """

    name = "clarabel"

    def __init__(self) -> None:
        import clarabel

        self._clarabel = clarabel
        self._key: tuple | None = None
        self._solver: Any = None

    def __getstate__(self) -> dict[str, Any]:
        return {"rebuild": True}  # neither the module nor a workspace pickles: rebuild on load

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__()  # type: ignore[misc]

    def _build(self, p: Array, q: Array, A: Array, b: Array) -> None:
        import scipy.sparse as sp

        clarabel = self._clarabel
        rows, cols = A.shape
        indptr = np.arange(0, rows * cols + 1, rows)
        indices = np.tile(np.arange(rows), cols)
        A_csc = sp.csc_matrix((A.T.ravel().copy(), indices, indptr), shape=A.shape)
        P_csc = sp.csc_matrix(np.diag(p))
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        settings.presolve_enable = False
        settings.input_sparse_dropzeros = False
        # no equilibration: an updated workspace keeps the scaling computed from the problem
        # it was built with, so its answers would depend on which instance came first
        # (tests/test_qp.py fails with it on); unscaled, every answer is a function of
        # its own instance alone, to the bit
        settings.equilibrate_enable = False
        # tight enough that degenerate vertices (zero multipliers on active bounds, where an
        # interior-point method converges slowest) come out within 1e-6 (tests/test_qp.py)
        settings.tol_gap_abs = settings.tol_gap_rel = 1e-12
        settings.tol_feas = 1e-12
        settings.tol_ktratio = 1e-7
        cones = [clarabel.NonnegativeConeT(rows)] if rows else []
        self._solver = clarabel.DefaultSolver(P_csc, q, A_csc, b, cones, settings)

    def __call__(self, p: Array, q: Array, G: Array, h: Array, lo: Array, hi: Array) -> QPResult:
        """Update the workspace with this instance and solve."""
        p, q, G, h, lo, hi = _as_arrays(p, q, G, h, lo, hi)
        n = q.shape[0]
        eye = np.eye(n)
        fin_lo, fin_hi = np.isfinite(lo), np.isfinite(hi)
        A = np.vstack([G, eye[fin_hi], -eye[fin_lo]])
        b = np.concatenate([h, hi[fin_hi], -lo[fin_lo]])
        key = (n, G.shape[0], tuple(fin_lo), tuple(fin_hi), tuple(p))
        try:
            if key != self._key or self._solver is None:
                self._build(p, q, A, b)
                self._key = key
            else:
                self._solver.update(q=q, A=A.T.ravel().copy(), b=b)
            sol = self._solver.solve()
        except Exception as exc:  # noqa: BLE001 - the backend must never crash a training run
            self._key = None
            return QPResult(None, "failed", self.name, message=f"{type(exc).__name__}: {exc}")
        status = self._clarabel.SolverStatus
        if sol.status in (status.Solved, status.AlmostSolved):
            x = np.asarray(sol.x, dtype=np.float64)
            if np.all(np.isfinite(x)):
                return QPResult(x, "optimal", self.name, message=str(sol.status))
        if sol.status in (status.PrimalInfeasible, status.AlmostPrimalInfeasible):
            return QPResult(None, "infeasible", self.name, message=str(sol.status))
        return QPResult(None, "failed", self.name, message=str(sol.status))


class QpsolversQP(QPSolver):
    """Any backend of ``qpsolvers`` by name, through ``solve_problem`` (status checked)."""

    def __init__(self, backend: str) -> None:
        self.name = backend

    def __call__(self, p: Array, q: Array, G: Array, h: Array, lo: Array, hi: Array) -> QPResult:
        """Solve one instance with the named qpsolvers backend."""
        import qpsolvers
        import scipy.sparse as sp

        p, q, G, h, lo, hi = _as_arrays(p, q, G, h, lo, hi)
        problem = qpsolvers.Problem(
            sp.csc_matrix(np.diag(p)),
            q,
            sp.csc_matrix(G) if G.shape[0] else None,
            h if G.shape[0] else None,
            lb=lo,
            ub=hi,
        )
        try:
            sol = qpsolvers.solve_problem(problem, solver=self.name)
        except Exception as exc:  # noqa: BLE001 - a library backend must never crash a run
            return QPResult(None, "failed", self.name, message=f"{type(exc).__name__}: {exc}")
        if sol.found and sol.x is not None and np.all(np.isfinite(sol.x)):
            return QPResult(np.asarray(sol.x, dtype=np.float64), "optimal", self.name)
        # qpsolvers reports "not found" for infeasible and failed solves alike; decide by LP
        if not _feasible(G, h, lo, hi):
            return QPResult(None, "infeasible", self.name)
        return QPResult(None, "failed", self.name, message="no solution found")


def _as_arrays(p: Any, q: Any, G: Any, h: Any, lo: Any, hi: Any) -> tuple[Array, ...]:
    q = np.asarray(q, dtype=np.float64)
    h = np.asarray(h, dtype=np.float64).reshape(-1)
    G = np.asarray(G, dtype=np.float64).reshape(h.shape[0], q.shape[0])
    return (
        np.asarray(p, dtype=np.float64),
        q,
        G,
        h,
        np.asarray(lo, dtype=np.float64),
        np.asarray(hi, dtype=np.float64),
    )


def _feasible(G: Array, h: Array, lo: Array, hi: Array) -> bool:
    from scipy.optimize import linprog

    n = lo.shape[0]
    res = linprog(
        np.zeros(n),
        A_ub=G if G.shape[0] else None,
        b_ub=h if G.shape[0] else None,
        bounds=[
            (None if not np.isfinite(a) else a, None if not np.isfinite(b) else b)
            for a, b in zip(lo, hi, strict=True)
        ],
    )
    return bool(res.status == 0)


def available_backends() -> list[str]:
    """Names accepted by :func:`make_qp_solver`."""
    import qpsolvers

    return ["auto", "exact", *sorted(set(qpsolvers.available_solvers) | {"clarabel"})]


def make_qp_solver(name: str) -> QPBackend:
    """The backend for ``name``: ``"exact"``, ``"clarabel"`` or another qpsolvers name.

    ``"auto"`` depends on the problem's shape: see :func:`wrappers.qp.select_backends`.
    """
    from safe_envs.errors import check_choice

    choices = [b for b in available_backends() if b != "auto"]
    check_choice("solver", name, choices)
    if name == "exact":
        return ExactQP()
    if name == "clarabel":
        return ClarabelQP()
    return QpsolversQP(name)


class _LazyClarabel:
    """Clarabel built on first use (the second opinion behind the exact solvers is rarely asked)."""

    name = "clarabel"

    def __init__(self) -> None:
        self._solver: ClarabelQP | None = None

    def __call__(self, p: Any, q: Any, G: Any, h: Any, lo: Any, hi: Any) -> QPResult:
        """Solve with a (then persistent) Clarabel workspace."""
        if self._solver is None:
            self._solver = ClarabelQP()
        return self._solver(p, q, G, h, lo, hi)

    def __getstate__(self) -> dict[str, Any]:
        return {"_solver": None}  # a Clarabel workspace does not pickle; rebuild on demand
