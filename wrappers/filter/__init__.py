r"""The control-barrier-function safety filter: the closest safe action to any policy's action.

:class:`SafetyFilter` solves, at the current state ``x`` and for the policy's
proposal ``u_ref`` (chapter eq. 9.33, with the input bounds of ``U``)::

    u*(x) = argmin_u  1/2 ||u - u_ref||^2
            s.t.      L_f h_j(x) + L_g h_j(x) u + min_w grad h_j(x) . E w
                           >= -alpha_dt(h_j(x)) + m_j(x)        for every barrier j
                      u_min <= u <= u_max

robust to the declared disturbance, with the sampled-data margin ``m_j`` of the
zero-order-hold plant, in the zeroing (eq. 9.31) or reciprocal (eq. 9.29) form,
and reports a :class:`FilterResult` that any caller can check;
:meth:`SafetyFilter.filter_batch` does the same for many states
(:class:`BatchFilterResult`).

The modules, each importing only those above it (and :mod:`wrappers.qp`, the
boundary every QP goes through):

* :mod:`wrappers.filter.results`: :class:`FilterResult`, :class:`BatchFilterResult`;
* :mod:`wrappers.filter.options`: the options' choices and limits, the checks of
  ``alpha``, of the barriers and of their relative degree;
* :mod:`wrappers.filter.kernels`: the compiled passes (rows, test and one-input
  solve);
* :mod:`wrappers.filter.rows`: the rows ``G u <= b`` at one state, written out
  (robustness, sampled data, reciprocal form), and the test of a point against them;
* :mod:`wrappers.filter.batch`: the batch path;
* :mod:`wrappers.filter.scalar`: :class:`SafetyFilter` (fallbacks, checks, the
  screen of many rows, the warm start).
"""

from wrappers.filter.batch import BATCH_LOOP_MAX as BATCH_LOOP_MAX
from wrappers.filter.kernels import _decision_constants as _decision_constants
from wrappers.filter.kernels import _one_input_batch_decisions as _one_input_batch_decisions
from wrappers.filter.kernels import _one_input_decision as _one_input_decision
from wrappers.filter.kernels import _rows_met as _rows_met
from wrappers.filter.options import EXACT_MAX_VARIABLES as EXACT_MAX_VARIABLES
from wrappers.filter.options import FORMS as FORMS
from wrappers.filter.options import RECIPROCALS as RECIPROCALS
from wrappers.filter.options import RELATIVE_DEGREE_PROBES as RELATIVE_DEGREE_PROBES
from wrappers.filter.options import RELAXATIONS as RELAXATIONS
from wrappers.filter.options import SCREEN_MARGIN as SCREEN_MARGIN
from wrappers.filter.options import SCREEN_MIN_ROWS as SCREEN_MIN_ROWS
from wrappers.filter.results import BatchFilterResult, FilterResult
from wrappers.filter.scalar import SafetyFilter
from wrappers.qp import ROW_TOL as ROW_TOL

__all__ = ["BatchFilterResult", "FilterResult", "SafetyFilter"]
