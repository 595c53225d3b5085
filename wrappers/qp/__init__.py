"""Small convex QPs with box bounds, the kind every safety filter of this package builds.

The problem (:class:`QPProblem`), with a diagonal positive weight ``p``::

    minimize_x   1/2 x^T diag(p) x + q^T x
    subject to   G x <= h                       (k general rows; G is k x n)
                 lo <= x <= hi                  (box; +-inf allowed)

For the CBF-QP (chapter eq. 9.33) ``x = u``, ``p = 1`` and ``q = -u_ref``: the
Euclidean projection of ``u_ref`` onto the polyhedron; for the CLF-CBF QP
(eq. 9.34) ``x = (u, delta)``. Every shield of the package solves through one
boundary, :func:`solve`:

* a **backend** (:class:`QPBackend`: ``backend(p, q, G, h, lo, hi) -> QPResult``)
  chosen by :func:`select_backends` from a name and the problem's shape;
* **every answer is checked** before it leaves (:meth:`QPProblem.accept`):
  finite, inside the box (to ``BOX_TOL``) and every row met, to ``ROW_TOL`` of
  the row's own scale (:mod:`wrappers.qp.problem` writes the test down); an
  answer that fails is never returned as optimal: the next backend is tried, and
  the caller's fallback acts when none passes;
* a backend that raises is reported as ``"failed"``, never propagated;
* a proposal of any finite magnitude: one further than ``REFERENCE_LIMIT (1 +
  box width)`` outside the box is first pulled back along the ray from its
  clipped point (:func:`bounded_reference`; :mod:`wrappers.qp.boundary` says why
  the answer is still the projection), and the filters flag it
  (``fallback="rescaled_reference"``).

Backends:

* ``"exact"``: solvers of our own that return the exact optimum (up to
  floating point) in a finite number of steps, without iterations to
  tolerance:

  - one variable: the feasible set is an interval, the answer a clip;
  - one general row: the multiplier ``lambda`` of ``a^T x <= b`` solves the
    monotone piecewise-linear equation ``a^T clip(-(q + lambda a) / p, lo, hi) = b``,
    located exactly between its sorted breakpoints;
  - otherwise: the dual active-set method of Goldfarb and Idnani (1983),
    which needs no feasible start and detects infeasibility (on plain floats
    while ``n (n + k) <= SMALL_ACTIVE_SET``, with numpy above).

  :func:`solve_on_active_set` is the warm start for a sequence of similar
  problems: the minimiser of a guessed active set, returned only when the KKT
  conditions certify it as the optimum.

* ``"clarabel"`` (default for anything else) with a persistent workspace: the
  sparse CSC matrices keep a fixed pattern, so each call only updates
  ``q``, ``A`` and ``b`` and re-solves (about 20 us instead of the ~800 us of a
  fresh ``qpsolvers.solve_qp`` call); any other ``qpsolvers`` backend by name.

``"auto"`` takes the exact solvers for small problems with Clarabel behind
them (consulted only when the exact answer is rejected or reports
infeasibility), Clarabel alone for large ones.

The modules, each importing only those above it:

* :mod:`wrappers.qp.problem`: :class:`QPProblem` and its answer check,
  :class:`QPResult`, the :class:`QPBackend` protocol, the tolerances;
* :mod:`wrappers.qp.active_set`: the dual active-set method and its warm start;
* :mod:`wrappers.qp.exact`: the exact solvers by shape, as backends;
* :mod:`wrappers.qp.backends`: Clarabel and the qpsolvers backends;
* :mod:`wrappers.qp.boundary`: :func:`solve`, :func:`select_backends`,
  :func:`bounded_reference`;
* :mod:`wrappers.qp.batch`: the one-variable projection and the row check over
  many states at once.
"""

from wrappers.qp.active_set import _solve_goldfarb_idnani as _solve_goldfarb_idnani
from wrappers.qp.active_set import _solve_goldfarb_idnani_small as _solve_goldfarb_idnani_small
from wrappers.qp.active_set import solve_on_active_set
from wrappers.qp.backends import (
    ClarabelQP,
    QPSolver,
    QpsolversQP,
    available_backends,
    make_qp_solver,
)
from wrappers.qp.batch import project_box_halfspace_batch, rows_met_batch
from wrappers.qp.boundary import (
    EXACT_MAX_SIZE,
    REFERENCE_LIMIT,
    bounded_reference,
    select_backends,
    solve,
)
from wrappers.qp.exact import SMALL_ACTIVE_SET, ExactQP, IntervalQP, solve_exact, solve_interval
from wrappers.qp.problem import BOX_TOL, ROW_TOL, QPBackend, QPProblem, QPResult

__all__ = [
    "BOX_TOL",
    "EXACT_MAX_SIZE",
    "REFERENCE_LIMIT",
    "ROW_TOL",
    "SMALL_ACTIVE_SET",
    "ClarabelQP",
    "ExactQP",
    "IntervalQP",
    "QPBackend",
    "QPProblem",
    "QPResult",
    "QPSolver",
    "QpsolversQP",
    "available_backends",
    "bounded_reference",
    "make_qp_solver",
    "project_box_halfspace_batch",
    "rows_met_batch",
    "select_backends",
    "solve",
    "solve_exact",
    "solve_interval",
    "solve_on_active_set",
]
