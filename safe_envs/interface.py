"""The interface every environment of the package declares to the generic tooling.

Generic code (the shields' tools, reachability, training, evaluation) reaches
an environment only through ``env.unwrapped.safety`` (its
:class:`~safe_envs.spec.SafetySpec`) and the methods of :class:`SafeEnv`; it
never dispatches on the env's class, probes its private attributes or names
it. Adding an environment is adding one module whose env class subclasses
:class:`SafeEnv` (plus its registration in :mod:`safe_envs` and its tests).

What an env declares (defaults say "nothing to offer" where that is a valid
answer):

- its **certified region**: :meth:`SafeEnv.sample_certified_kwargs`
  draws constructor kwargs from the region where its certificate holds,
  :meth:`SafeEnv.certified_edges` lists configurations at the region's edges,
  :meth:`SafeEnv.region_map_grid` the sweep ``python -m eval.region_map`` maps it on;
- its **nominal controller**: :meth:`SafeEnv.nominal_policy`, the
  safety-blind reference ``k(x)`` a shield corrects (chapter eq. 9.33);
- its **reachability problems** (chapter 9.4): :meth:`SafeEnv.reachability_problems`
  (name -> factory of a :class:`safe_envs.reachability.ReachabilityProblem`),
  :attr:`SafeEnv.default_reachability_problem`, and
  :meth:`SafeEnv.shipped_tables` (the value tables that ship in
  ``safe_envs/data/hj``);
- its **report extras**: :meth:`SafeEnv.trace_signals` (per-step signals the
  evaluation records), :meth:`SafeEnv.report_layout` (the episode's workspace
  geometry), :meth:`SafeEnv.report_figures` (declarative figure specs the
  report draws from those signals), :meth:`SafeEnv.constraint_unit` (the unit
  of the constraint values ``h_j(x)``, printed beside every ``min h``),
  :meth:`SafeEnv.success_definition` (what ``info["is_success"]`` means, printed
  beside every success rate) and :meth:`SafeEnv.shield_return_note` (why a
  shield changes a policy's return, printed where it does).

Everything here is plain data and plain methods: drawing lives in ``eval``,
solving in ``wrappers``. :func:`env_class` resolves a registered id to its
class (without making an env) and :func:`safe_env` unwraps an env and checks
that it declares this interface; :func:`plant_with_spec` unwraps any env (a
package env or a user's own) and checks that it exposes what a shield reads,
its true ``state`` and its ``safety`` spec.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from safe_envs.errors import (
    ConfigurationError,
    ConfigurationTypeError,
    check_keywords,
    keyword_names,
)
from safe_envs.region_grid import RegionGrid
from safe_envs.spec import SafetySpec

__all__ = [
    "Figure",
    "Line",
    "Panel",
    "Reference",
    "SafeEnv",
    "SignalFigure",
    "WorkspaceFigure",
    "check_env",
    "env_class",
    "plant_with_spec",
    "safe_env",
]


@dataclass(frozen=True)
class Line:
    """One curve of a :class:`Panel`: a recorded signal (or one component of it) over time.

    A signal recorded at the reset and at every step is drawn from ``t = 0``; one
    that :meth:`SafeEnv.trace_signals` only returns on steps (it needs ``info``)
    from ``t = dt``.

    Attributes:
        signal: a key of :meth:`SafeEnv.trace_signals`.
        label: legend text; ``"{config}"`` is replaced by the configuration's label
            (``"solid"`` lines). A ``"dotted"`` line's label is one legend entry in
            black for every configuration; empty: no legend entry.
        index: the component of a vector signal (``None`` for a scalar signal).
        scale: the factor the values are multiplied by before drawing (unit changes).
        style: ``"solid"`` (the configuration's colour), ``"dotted"`` (the same
            colour, thin: a reference that belongs to the curve) or ``"shared"``
            (drawn once, grey, from the longest episode: a signal every
            configuration shares, like the lead car's speed).
    """

    signal: str
    label: str = "{config}"
    index: int | None = None
    scale: float = 1.0
    style: str = "solid"


@dataclass(frozen=True)
class Reference:
    """A horizontal line on a :class:`Panel` (a limit, a set point)."""

    value: float
    label: str


@dataclass(frozen=True)
class Panel:
    """One axis of a :class:`SignalFigure`: lines over time with their unit.

    A panel with several ``"solid"`` lines (one per link, per barrier) draws each
    configuration in its colour and each line in its own line style; the legend
    keys both, its title naming what the line styles tell apart (``style_key``,
    e.g. ``"link"``).
    """

    title: str
    ylabel: str
    lines: tuple[Line, ...]
    references: tuple[Reference, ...] = ()
    style_key: str = "curve"


@dataclass(frozen=True)
class SignalFigure:
    """Time series of the first recorded episode of each configuration, one panel per row.

    Attributes:
        name: the file suffix (``<Env>_<name>.png``).
        caption: the report's caption.
        panels: the panels, top to bottom.
    """

    name: str
    caption: str
    panels: tuple[Panel, ...]


@dataclass(frozen=True)
class WorkspaceFigure:
    """Planar paths of a point (or of the arm's links) over the episode's workspace.

    Reads :meth:`SafeEnv.report_layout` of the first recorded episode:
    ``"disks"`` (rows ``(x, y, r, clearance)``: obstacles drawn with their
    clearance), ``"target"`` ``(x, y)`` and ``"reach"`` (a circle of that radius
    around the origin), all optional.

    Attributes:
        name: the file suffix (``<Env>_<name>.png``).
        caption: the report's caption.
        path_signal: the signal (``(2,)`` per step) whose path is drawn.
        title: the axis title.
    """

    name: str
    caption: str
    path_signal: str
    title: str = "Paths"


Figure = SignalFigure | WorkspaceFigure


#: ``step(x, u, w, h)``: the state after ``h`` seconds of ``u`` and ``w`` held (batched rows)
HeldPlant = Callable[[np.ndarray, np.ndarray, np.ndarray, float], np.ndarray]


class SafeEnv(gym.Env):
    """A Gymnasium env with a :class:`~safe_envs.spec.SafetySpec` and the declared interface.

    Subclasses implement ``safety`` (the current episode's spec) and
    ``state`` (a copy of the true state), and override what they offer of the
    methods below. Generic code calls them on ``env.unwrapped``.

    Subclasses that keep their render canvas in ``_canvas`` and their spec in
    ``_safety`` (built by ``_build_spec()``, ``None`` before the first reset)
    inherit :meth:`close` and pickling: the canvas is dropped and the spec
    (closures over the env) is rebuilt on unpickling.

    A keyword argument the subclass's constructor does not take is refused before the
    constructor runs, as an :class:`~safe_envs.errors.UnknownOptionError` that names the
    closest argument (``gym.make(id, n_link=3)``: "Did you mean 'n_links'?").
    """

    def __new__(cls, *args: Any, **kwargs: Any) -> Any:
        """Check the constructor's keyword names (the values are the constructor's to check)."""
        if "allow_uncertified" in kwargs:
            raise ConfigurationError(
                f"{cls.__name__}: allow_uncertified is a shield's option: the env builds every "
                "configuration in its documented ranges (env.unwrapped.safety.uncertified says "
                "why one is not certified); pass allow_uncertified=True to the shield instead "
                "(CBFSafetyWrapper(env, allow_uncertified=True), "
                "SafetyFilter(spec, allow_uncertified=True))"
            )
        if kwargs:
            names = _init_keywords(cls)
            if names is not None and not kwargs.keys() <= names:
                check_keywords(cls.__name__, kwargs, names)
        return super().__new__(cls)

    #: the id :data:`safe_envs.ENV_IDS` registers the class under (``"safe_envs/Name-v0"``);
    #: what the env writes into its value-table references and reachability problems
    env_id: ClassVar[str | None] = None
    #: the default of :meth:`reachability_problems` (``None``: the env has none)
    default_reachability_problem: ClassVar[str | None] = None

    # ------------------------------------------------------------------ region
    @property
    def uncertified(self) -> tuple[str, ...]:
        """Why this configuration lies outside the env's certified region (empty: certified).

        One line per violated condition, each beginning ``physics:`` or ``method:``
        (:func:`~safe_envs.errors.refusal_kind`): the constructor's verdict on the
        parameters and any fixed layout (subclasses record it as ``_uncertified``). An
        episode's spec may add what its layout adds (``SafetySpec.uncertified``). The
        env builds either way; the shields refuse an uncertified spec unless given
        ``allow_uncertified=True``.
        """
        return tuple(getattr(self, "_uncertified", ()))

    @classmethod
    def sample_certified_kwargs(cls, rng: np.random.Generator) -> dict[str, Any]:
        """Constructor kwargs drawn at random from the certified region."""
        raise NotImplementedError(f"{cls.__name__} declares no certified region sampler")

    @classmethod
    def certified_edges(cls) -> list[dict[str, Any]]:
        """Constructor kwargs at the edges of the certified region (may be empty)."""
        return []

    @classmethod
    def region_map_grid(cls) -> RegionGrid | None:
        """The grid ``python -m eval.region_map`` maps the certified region on (or ``None``).

        A :class:`~safe_envs.region_grid.RegionGrid`: every parameter that matters for the
        certificate varied alone over its documented range, and 2-D slices where two
        interact. ``None`` (the default): none declared, and the map says so.
        """
        return None

    def certification_states(self, rng: np.random.Generator, count: int) -> np.ndarray | None:
        """Up to ``count`` states where this episode's certificate is hardest (or ``None``).

        ``python -m wrappers.certify --hard N`` checks them beside its uniform samples
        (boundary states the uniform draw rarely hits: resting contacts, ``psi = 0``).
        Whether a state is in the certified set is left to the caller. The default: none.
        """
        return None

    def parametric_safety(self) -> SafetySpec | None:
        """The spec with the certificate's parameters as constant state coordinates (or ``None``).

        A proof over its state box (``python -m wrappers.certify --prove --parameters``)
        covers every parameter value in the box's ranges at once: each parameter is a
        coordinate with zero dynamics, so every trajectory keeps its value. The default:
        none.
        """
        return None

    def certification_plant(self) -> tuple[HeldPlant, np.ndarray] | None:
        """The true held plant for ``wrappers.certify``'s backup check (or ``None``).

        ``(step, vertices)``: ``step(x (N, n), u (N, m), w (N, k), h)`` is the state after
        ``h`` seconds of the action ``u`` and the disturbance ``w`` held; ``vertices`` are
        the corners of the disturbance's box (one zero row without one). The default:
        none, and the check integrates the spec's model ``f + g u + E w``.
        """
        return None

    # ------------------------------------------------------------------ control
    def nominal_policy(self) -> Callable[[np.ndarray], np.ndarray]:
        """The safety-blind reference controller ``obs -> action`` (chapter eq. 9.33's ``k``)."""
        raise NotImplementedError(f"{type(self).__name__} declares no nominal controller")

    # ------------------------------------------------------------------ reachability
    @classmethod
    def reachability_problems(cls) -> Mapping[str, Callable[..., Any]]:
        """Problem name -> ``factory(env, **options) -> ReachabilityProblem`` (may be empty).

        ``env`` is an instance of this class (unwrapped); ``options`` are the
        grid ``shape`` and the ``horizon`` (s) of ``python -m wrappers.hj compute``
        and whatever else the factory documents. The names are the choices of
        ``--problem``.
        """
        return {}

    @classmethod
    def shipped_tables(cls) -> list[tuple[str, str, dict[str, Any]]]:
        """``(table name, problem name, env kwargs)`` of each table in ``safe_envs/data/hj``.

        ``python -m wrappers.hj ship`` recomputes each with
        ``compute --env <env_id> --problem <problem name> --env-kwargs <env kwargs>``
        into ``<table name>.npz``.
        """
        return []

    # ------------------------------------------------------------------ reports
    def trace_signals(self, info: Mapping[str, Any] | None) -> dict[str, Any]:
        """Signals to record at this step (``info`` is ``None`` right after ``reset``).

        Name -> a number or a small array, recorded once per call; every name a
        figure of :meth:`report_figures` reads must be here on steps (and, to be
        drawn from ``t = 0``, right after the reset too).
        """
        return {}

    def report_layout(self) -> dict[str, Any]:
        """The current episode's workspace geometry for :class:`WorkspaceFigure` (or empty)."""
        return {}

    def report_figures(self) -> tuple[Figure, ...]:
        """The figures an evaluation report draws for this env from :meth:`trace_signals`."""
        return ()

    def success_definition(self) -> str | None:
        """What ``info["is_success"]`` means for this episode's configuration, one sentence.

        The report and the console summary print it beside every success rate (the rate
        counts episodes whose last step reports success). Plain text, the episode's own
        numbers in it (a tolerance, a band). ``None`` (the default): not declared, and the
        report says so.
        """
        return None

    def shield_return_note(self, policy: str) -> str | None:
        """Why a shield changes ``policy``'s return on this env, one sentence (or ``None``).

        ``policy``: a built-in's name (``"nominal"``, ``"clf_cbf"``, ``"random"``,
        ``"zero"``) or ``"agent"`` (a trained one). The report prints it where the
        shielded return differs from the unshielded one by more than their intervals
        (e.g. a controller blind to what the shield enforces is pushed onto a detour
        that costs reward). ``None`` (the default): nothing declared, and the report says
        that the return differs without saying why.
        """
        return None

    def constraint_unit(self) -> str | None:
        """The unit of the constraint values ``h_j(x)`` (``info["min_constraint"]``).

        Plain text as tables print it, powers with ``^`` (``"m"``, ``"m^2"``); ``""`` for
        dimensionless values; constraints in several units list them all
        (``"m, rad/s or rad"``). ``None`` (the default): not declared, and the
        report says so.
        """
        return None

    # ------------------------------------------------------------------ plumbing
    def close(self) -> None:
        """Close the render window, if one is open."""
        canvas = getattr(self, "_canvas", None)
        if canvas is not None:
            canvas.close()
            self._canvas = None

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_canvas"] = None
        state["_spec_built"] = state.pop("_safety", None) is not None
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        built = state.pop("_spec_built", False)
        self.__dict__.update(state)
        self.__dict__["_safety"] = self._build_spec() if built else None  # type: ignore[attr-defined]


_INIT_KEYWORDS: dict[type, frozenset[str] | None] = {}


def _init_keywords(cls: type) -> frozenset[str] | None:
    """The keyword names ``cls.__init__`` takes (``None``: ``**kwargs``), once per class."""
    if cls not in _INIT_KEYWORDS:
        names = keyword_names(cls.__init__)  # type: ignore[misc]
        _INIT_KEYWORDS[cls] = None if names is None else frozenset(names)
    return _INIT_KEYWORDS[cls]


def env_class(env_id: str) -> type:
    """The class a registered id makes (its entry point, imported), without making an env."""
    entry = gym.spec(env_id).entry_point
    if callable(entry):
        return entry  # type: ignore[return-value]
    module, _, name = str(entry).partition(":")
    return getattr(importlib.import_module(module), name)


def check_env(owner: str, env: Any, *, vector: bool = False) -> None:
    """Refuse what is not a Gymnasium env (``vector``: a vector env), saying what to pass.

    The usual mistakes get their fix: an env id where the env belongs (``gym.make(id)``),
    a vector env where a single env belongs or the other way round.

    Raises:
        ConfigurationTypeError: ``env`` is not what ``owner`` wraps.
    """
    from gymnasium.vector import VectorEnv

    want, other = (VectorEnv, gym.Env) if vector else (gym.Env, VectorEnv)
    if isinstance(env, want):
        return
    kind = "a gymnasium VectorEnv" if vector else "a gymnasium.Env"
    if isinstance(env, str):
        make = f"gym.make_vec({env!r}, num_envs)" if vector else f"gym.make({env!r})"
        fix = f"; pass {make}, not its id"
    elif isinstance(env, other):
        fix = (
            "; a single env is shielded with CBFSafetyWrapper"
            if vector
            else "; a vector env is shielded with VectorCBFSafetyWrapper"
        )
    else:
        fix = ""
    raise ConfigurationTypeError(f"{owner}: env must be {kind}, got {type(env).__name__}{fix}")


def safe_env(env: Any) -> SafeEnv:
    """``env.unwrapped`` (``env`` may be wrapped), checked to be a :class:`SafeEnv`."""
    base = getattr(env, "unwrapped", env)
    if not isinstance(base, SafeEnv):
        raise ConfigurationTypeError(
            f"{type(base).__name__} is not a safe_envs.interface.SafeEnv: it declares no nominal "
            "controller, reachability problems or report extras (subclass SafeEnv and implement "
            "them, or pass what you need explicitly)"
        )
    return base


def plant_with_spec(env: Any, reads: str) -> Any:
    """``env.unwrapped``, checked to expose a true ``state`` and a ``safety`` spec.

    What every shield and wrapper that works from the model reads (any env, not only a
    :class:`SafeEnv`: a user's own env with a :class:`~safe_envs.spec.SafetySpec` works
    too). The attributes are looked up on the class (properties) or the instance
    without being evaluated (a spec is built at the first reset). ``reads`` completes
    the error: what the caller needs them for.

    Raises:
        ConfigurationError: one attribute is missing, naming it.
    """
    base = getattr(env, "unwrapped", env)
    for attr in ("state", "safety"):
        if not (hasattr(type(base), attr) or attr in vars(base)):
            raise ConfigurationError(f"{type(base).__name__} has no `{attr}` attribute: {reads}")
    return base
