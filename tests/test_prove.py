"""The interval prover: sound enclosures, a proof of AdaptiveCruise, its checker, its refusals."""

from __future__ import annotations

import dataclasses
import json
from fractions import Fraction
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import safe_envs  # noqa: F401
from safe_envs import Barrier, SafetySpec
from safe_envs.enclosure import Enclosures, TermEnclosure
from safe_envs.errors import ConfigurationError, SpecificationError
from safe_envs.intervals import Interval, stack
from wrappers import SafetyFilter
from wrappers.certify import _rows, certify, main
from wrappers.prove import prove
from wrappers.prove.artifact import check_proof, write_proof
from wrappers.prove.counterexample import filter_rows, in_certified_set
from wrappers.prove.rows import row_bounds, row_setting

ACC = "safe_envs/AdaptiveCruise-v0"
SHIPPED = Path(__file__).resolve().parents[1] / "safe_envs" / "data" / "proofs"


@pytest.fixture(scope="module")
def cruise() -> SafetySpec:
    env = gym.make(ACC).unwrapped
    env.reset(seed=0)
    return env.safety


# ---------------------------------------------------------------------- interval arithmetic
def test_every_operation_encloses_the_exact_real_result() -> None:
    rng = np.random.default_rng(0)
    a = rng.uniform(-10, 10, (500, 2))
    b = rng.uniform(-10, 10, (500, 2))
    b[:, 0] = np.where(np.abs(b[:, 0]) < 1e-3, 1.0, b[:, 0])
    x = Interval(np.minimum(a[:, 0], a[:, 1]), np.maximum(a[:, 0], a[:, 1]))
    y = Interval(np.minimum(b[:, 0], b[:, 1]), np.maximum(b[:, 0], b[:, 1]))
    y = Interval(np.where(y.lo * y.hi <= 0, 0.5, y.lo), np.where(y.lo * y.hi <= 0, 2.0, y.hi))
    ops = {
        "+": (x + y, lambda p, q: p + q),
        "-": (x - y, lambda p, q: p - q),
        "*": (x * y, lambda p, q: p * q),
        "/": (x / y, lambda p, q: p / q),
        "sqr": (x.sqr(), lambda p, q: p * p),
        "c*": (0.1 * x, lambda p, q: Fraction(0.1) * p),
    }
    for name, (enclosure, exact) in ops.items():
        for i in range(0, 500, 7):
            for s in (0.0, 0.37, 1.0):  # points of x and y, taken as exact reals
                p = Fraction(float(x.lo[i])) + Fraction(s) * Fraction(float(x.width[i]))
                p = min(max(p, Fraction(float(x.lo[i]))), Fraction(float(x.hi[i])))
                q = Fraction(float(y.lo[i])) + Fraction(1 - s) * Fraction(float(y.width[i]))
                q = min(max(q, Fraction(float(y.lo[i]))), Fraction(float(y.hi[i])))
                z = exact(p, q)
                assert Fraction(float(enclosure.lo[i])) <= z <= Fraction(float(enclosure.hi[i])), (
                    name
                )


def test_the_rounding_is_outward_even_where_the_float_result_is_exact() -> None:
    one = Interval.point(1.0) + 2.0
    assert one.lo < 3.0 < one.hi
    assert (Interval.point(3.0) - 3.0).contains(0.0)
    assert not (Interval.point(0.0) * np.inf).check().all()


# ---------------------------------------------------------------------- cruise's enclosures
def _boxes(spec: SafetySpec, rng: np.random.Generator, count: int, scale: float) -> Interval:
    lo, hi = spec.state_box
    centre = rng.uniform(lo, hi, (count, 3))
    half = rng.uniform(0, scale, (count, 3)) * (hi - lo)
    return Interval(np.clip(centre - half, lo, hi), np.clip(centre + half, lo, hi))


@pytest.mark.parametrize("scale", [1e-4, 0.01, 0.2])
def test_cruise_term_enclosures_hold_every_sampled_value(cruise: SafetySpec, scale: float) -> None:
    rng = np.random.default_rng(1)
    boxes = _boxes(cruise, rng, 60, scale)
    t = cruise.enclosures.terms(boxes)
    for i in range(60):
        xs = rng.uniform(boxes.lo[i], boxes.hi[i], (200, 3))
        xs[:8] = [
            np.where(np.array(c), boxes.hi[i], boxes.lo[i])
            for c in np.ndindex(2, 2, 2)  # the corners too
        ]
        for x in xs:
            p = cruise.barrier_terms(x, generic=True)
            assert t.values[i].contains(p.values).all()
            assert t.drift[i].contains(p.drift).all()
            assert t.input[i].contains(np.asarray(p.input)).all()
            assert t.disturbance[i].contains(p.disturbance).all()
            assert t.rate_bound[i].contains(p.rate_bound).all()


def _phi(spec: SafetySpec, x: np.ndarray, u: np.ndarray, w: np.ndarray) -> np.ndarray:
    _, grads = spec.barrier_values_and_grads(x)
    return grads @ (spec.f(x) + spec.g(x) @ u + spec.disturbance.matrix @ w)


def test_cruise_flow_and_rate_enclosures_hold_every_sampled_value(cruise: SafetySpec) -> None:
    rng = np.random.default_rng(2)
    boxes = _boxes(cruise, rng, 40, 0.02)
    U = Interval(cruise.action_low, cruise.action_high)
    W = Interval(cruise.disturbance.low, cruise.disturbance.high)
    flow = cruise.enclosures.flow(boxes, U, W)
    rate = cruise.enclosures.rate(boxes, U, W, W)
    for i in range(40):
        for _ in range(50):
            x = rng.uniform(boxes.lo[i], boxes.hi[i])
            u = rng.uniform(cruise.action_low, cruise.action_high)
            w, w2 = rng.uniform(W.lo, W.hi, (2, 1))
            held = cruise.f(x) + cruise.g(x) @ u
            assert flow[i].contains(held + cruise.disturbance.matrix @ w).all()
            xdot = held + cruise.disturbance.matrix @ w2
            eps = 1e-6 * (1 + np.abs(x))
            grad = np.stack([(_phi(cruise, x + e, u, w) - _phi(cruise, x - e, u, w)) / (2 * e[j])
                             for j, e in enumerate(np.diag(eps))], axis=-1)  # fmt: skip
            value = grad @ xdot  # d/ds phi_j along the trajectory under w2
            tol = 1e-5 * (1 + np.abs(value))
            assert np.all(rate.lo[i] - tol <= value) and np.all(value <= rate.hi[i] + tol)


def test_the_filter_s_rows_lie_in_their_interval_form(cruise: SafetySpec) -> None:
    rng = np.random.default_rng(3)
    shield = SafetyFilter(cruise)
    boxes = _boxes(cruise, rng, 200, 0.001)
    xs = boxes.mid
    xs = xs[in_certified_set(cruise, xs)]
    _, G, b = _rows(shield, xs)
    u = rng.uniform(-1, 1, (len(xs), 1))
    r = b - np.einsum("nkm,nm->nk", G, u)  # r_j(x, u) >= 0 is row j met
    bounds = row_bounds(cruise.enclosures.terms(Interval.point(xs)), row_setting(cruise), u)
    tol = 1e-9 * (1 + np.abs(r))
    assert np.all(bounds.lo - tol <= r) and np.all(r <= bounds.hi + tol)


# ---------------------------------------------------------------------- the proof
def test_cruise_at_its_defaults_is_proved(cruise: SafetySpec, tmp_path: Path) -> None:
    result = prove(cruise)
    assert result.passed and result.volume_proved == pytest.approx(1.0)
    assert result.count("P") > 100 and result.cells < 5000 and result.row_slack >= 0
    path = write_proof(result, cruise, tmp_path / "p.json", env_id=ACC)
    assert check_proof(path).passed


@pytest.mark.parametrize("name", ["AdaptiveCruise-v0.json", "AdaptiveCruise-v0-mass.json"])
def test_the_shipped_proofs_re_check(name: str, capsys: pytest.CaptureFixture[str]) -> None:
    path = SHIPPED / name
    result = check_proof(path)
    assert result.passed and result.proved > 100, result.summary()
    assert main(["--check", str(path)]) == 0
    assert "CHECKED" in capsys.readouterr().out


def test_the_mass_proof_covers_the_whole_mass_range() -> None:
    doc = json.loads((SHIPPED / "AdaptiveCruise-v0-mass.json").read_text())
    assert doc["parameters"] and doc["spec"]["state_names"][3] == "mass"
    lo, hi = doc["spec"]["state_box"]
    assert (lo[3], hi[3]) == (500.0, 50_000.0)


@pytest.mark.parametrize("mass", [500.0, 1650.0, 50_000.0])
def test_the_mass_range_spec_is_the_env_s_at_each_mass(mass: float) -> None:
    env = gym.make(ACC, mass=mass).unwrapped
    env.reset(seed=0)
    own, wide = env.safety, env.parametric_safety()
    rng = np.random.default_rng(4)
    xs = rng.uniform(own.state_box[0], own.state_box[1], (300, 3))
    xm = np.concatenate([xs, np.full((300, 1), mass)], axis=1)
    for x, y in zip(xs, xm, strict=True):
        a, b = own.barrier_terms(x, generic=True), wide.barrier_terms(y, generic=True)
        for p, q in zip(a, b, strict=True):
            np.testing.assert_allclose(np.asarray(p), np.asarray(q), rtol=1e-12, atol=1e-12)
    boxes = Interval(xm - 0.01, xm + 0.01)
    t = wide.enclosures.terms(boxes)
    for i, y in enumerate(xm):
        p = wide.barrier_terms(y, generic=True)
        assert t.values[i].contains(p.values).all() and t.drift[i].contains(p.drift).all()
        assert t.rate_bound[i].contains(p.rate_bound).all()
        assert t.disturbance[i].contains(p.disturbance).all()
        assert t.input[i].contains(np.asarray(p.input)).all()


def _tampered(tmp_path: Path, change) -> Path:
    doc = json.loads((SHIPPED / "AdaptiveCruise-v0.json").read_text())
    change(doc)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    return path


def test_the_checker_refuses_a_tampered_proof(tmp_path: Path) -> None:
    def flip_witness(doc: dict) -> None:
        proved = [e for e in doc["leaves"] if e["verdict"] == "proved"]
        for e in proved:
            e["witness"] = [1.0]  # full throttle proves no cell near the boundary

    def drop_leaf(doc: dict) -> None:
        doc["leaves"].pop()

    def move_box(doc: dict) -> None:
        doc["leaves"][0]["box"][1][0] *= 0.5

    def other_spec(doc: dict) -> None:
        doc["spec"]["dt"] = 0.05

    def empty_claim(doc: dict) -> None:
        e = next(e for e in doc["leaves"] if e["verdict"] == "proved")
        e["verdict"] = "empty"

    for change in (flip_witness, drop_leaf, move_box, other_spec, empty_claim):
        result = check_proof(_tampered(tmp_path, change))
        assert not result.passed, change.__name__


# ---------------------------------------------------------------------- mistakes: one line
@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["--check", "no/such/proof.json"], ["--check", "no/such/proof.json", "allowed"]),
        (["--env", "safe_envs/ArmReach-v0", "--prove"], ["--prove", "enclosures", "allowed"]),
        (["--env", ACC, "--out", "x.json"], ["--out", "needs --prove"]),
        (["--env", ACC, "--parameters"], ["--parameters", "needs --prove"]),
        (
            ["--env", "safe_envs/SteppingStones-v0", "--prove", "--parameters"],
            ["--parameters", "parametric", "allowed"],
        ),
        (["--check", "a.json", "--prove"], ["--check", "allowed"]),
        ([], ["--env"]),
        (["--env", ACC, "--prove", "--region", "3"], ["--region 3", "sampling", "allowed"]),
    ],
)
def test_a_mistake_is_one_line(argv: list[str], words: list[str], capsys) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert all(w in err for w in words), err


def test_a_file_that_is_no_proof_is_one_line(tmp_path: Path, capsys) -> None:
    path = tmp_path / "x.json"
    for text, words in [
        ("{}", "not a proof"),
        ("[1,", "not JSON"),
        ('{"format": "safe-envs interval proof, version 1"}', "lacks spec"),
    ]:
        path.write_text(text)
        assert main(["--check", str(path)]) == 2
        err = capsys.readouterr().err
        assert words in err and len(err.strip().splitlines()) == 1, err

    def bad_leaf(doc: dict) -> None:
        doc["leaves"][3] = {"verdict": "proved"}

    assert main(["--check", str(_tampered(tmp_path, bad_leaf))]) == 2
    assert "leaf 3 is malformed" in capsys.readouterr().err


def test_a_spec_without_enclosures_is_refused_by_the_api(cruise: SafetySpec) -> None:
    with pytest.raises(ConfigurationError, match="enclosures"):
        prove(dataclasses.replace(cruise, enclosures=None))


def test_enclosures_left_over_from_other_barriers_are_refused(cruise: SafetySpec) -> None:
    stale = dataclasses.replace(_small_rate_spec(cruise), enclosures=cruise.enclosures)
    with pytest.raises(SpecificationError, match="rate_bound"):
        prove(stale)


# ---------------------------------------------------------------------- refusals
def _scaled(b: Barrier, k: float) -> Barrier:
    return Barrier(b.name, b.h, b.grad, rate_bound=lambda x, dt, r=b.rate_bound: k * r(x, dt))


def _small_rate_spec(spec: SafetySpec) -> SafetySpec:
    enc = spec.enclosures

    def terms(x: Interval) -> TermEnclosure:
        t = enc.terms(x)
        return t._replace(rate_bound=t.rate_bound * 0.9)

    return dataclasses.replace(
        spec, barriers=tuple(_scaled(b, 0.9) for b in spec.barriers), fused_terms=None,
        fused_terms_flat=None, fused_terms_kernel=None,
        enclosures=dataclasses.replace(enc, terms=terms),
    )  # fmt: skip


@pytest.fixture(scope="module")
def small_rate(cruise: SafetySpec) -> tuple[SafetySpec, object]:
    """Cruise with every rate bound 10 % too small, and its (refused) proof."""
    spec = _small_rate_spec(cruise)
    return spec, prove(spec, max_cells=1500)


def test_a_rate_bound_ten_percent_too_small_is_refused(small_rate: tuple) -> None:
    wrong, result = small_rate
    assert not result.passed
    broken = [c for c in result.counterexamples() if c["kind"] == "rate bound broken"]
    assert broken
    ce = broken[0]
    x0, u, w = np.array(ce["state"]), np.array(ce["action"]), np.array(ce["disturbance"])
    assert wrong.in_certified_set(x0)
    j = [b.name for b in wrong.barriers].index(ce["barrier"])
    m = float(wrong.barriers[j].rate_bound(x0, wrong.dt))

    def rhs(_: float, x: np.ndarray) -> np.ndarray:
        return wrong.f(x) + wrong.g(x) @ u + wrong.disturbance.matrix @ w

    s = ce["time"]
    sol = solve_ivp(rhs, (0, s), x0, rtol=1e-12, atol=1e-12)  # independent integrator
    drop = _phi(wrong, x0, u, w)[j] - _phi(wrong, sol.y[:, -1], u, w)[j]
    assert drop > m * s * (1 + 1e-6), "the declared rate bound really is broken there"


@pytest.fixture(scope="module")
def weak(cruise: SafetySpec) -> tuple[SafetySpec, object]:
    """Cruise with half its braking force: the braking barrier asks for more."""
    spec = dataclasses.replace(cruise, action_low=np.array([-0.5]), action_high=np.array([0.5]))
    return spec, prove(spec, max_cells=1500)


def test_too_little_input_authority_is_refused(weak: tuple) -> None:
    weak, result = weak
    assert not result.passed
    rows = [c for c in result.counterexamples() if c["kind"] == "infeasible rows"]
    assert rows and rows[0]["rows"] == "filter"
    shield = SafetyFilter(weak, allow_uncertified=True)
    for ce in rows[:20]:
        x = np.array(ce["state"])
        assert weak.in_certified_set(x)
        assert not shield.filter(x, np.array([0.0])).feasible  # the filter itself says so


def _gap_spec(cruise: SafetySpec) -> SafetySpec:
    """Cruise with the plain gap ``h = D`` as its barrier: ``L_g h = 0`` identically."""
    d = cruise.enclosures.flow.args[0]  # the cruise design of the partial
    p = d.plant
    big_b = max(p.lead_max_brake, p.lead_max_accel)

    def rate_bound(x: np.ndarray, dt: float) -> np.ndarray:
        vm = x[..., 0] + p.a * dt
        return big_b + p.a + (p.f0 + p.f1 * vm + p.f2 * vm * vm) / p.mass

    gap = Barrier(
        "gap", h=lambda x: x[..., 2] + 0.0,
        grad=lambda x: np.broadcast_to([0.0, 0.0, 1.0], np.shape(x)).copy(),
        rate_bound=rate_bound,
    )  # fmt: skip

    def terms(x: Interval) -> TermEnclosure:
        v, vl, gap_ = x[..., 0], x[..., 1], x[..., 2]
        vm = v + Interval.point(p.a) * d.dt
        m = big_b + (p.a + (p.f0 + p.f1 * vm + p.f2 * vm.sqr()) / p.mass)
        zero = 0.0 * v
        return TermEnclosure(
            stack([gap_]), stack([vl - v]), stack([zero])[..., None], stack([zero]), stack([m])
        )

    def rate(x: Interval, u: Interval, w: Interval, w2: Interval) -> Interval:
        vdot = cruise.enclosures.flow(x, u, w2)[..., 0]
        return stack([(w2[..., 0] + 0.0 * vdot) - vdot])

    return SafetySpec(
        f=cruise.f, g=cruise.g, dt=cruise.dt, action_low=cruise.action_low,
        action_high=cruise.action_high, constraints=(gap,), barriers=(gap,),
        backup=cruise.backup, disturbance=cruise.disturbance, alpha=cruise.alpha,
        probe_state=cruise.probe_state, vectorized=True, state_box=cruise.state_box,
        enclosures=Enclosures(terms=terms, flow=cruise.enclosures.flow, rate=rate),
    )  # fmt: skip


def test_a_barrier_of_relative_degree_two_is_refused(cruise: SafetySpec) -> None:
    spec = _gap_spec(cruise)
    result = prove(spec, max_cells=500)
    assert not result.passed
    rows = [c for c in result.counterexamples() if c["kind"] == "infeasible rows"]
    assert rows and rows[0]["rows"] == "formula"  # the filter refuses the spec outright
    with pytest.raises(ConfigurationError):
        SafetyFilter(spec, allow_uncertified=True)
    x = np.array(rows[0]["state"])
    G, b, _ = filter_rows(spec, x[None])
    assert spec.in_certified_set(x) and np.all(G == 0.0) and np.any(b < 0.0)  # no u helps
    assert certify(spec, 2000).barriers[0].relative_degree_two  # the sampler agrees


def test_every_sampled_counterexample_lies_in_an_open_cell(weak: tuple) -> None:
    weak, result = weak
    report = certify(weak, 2000, rate_samples=10)
    assert report.infeasible > 0
    closed = [f for f in result.leaves if f.verdict == "P"]
    lo, hi = np.array([f.lo for f in closed]), np.array([f.hi for f in closed])
    for x in report.infeasible_states:
        inside = np.all((lo <= x) & (x <= hi), axis=1)
        assert not inside.any(), f"{x} was sampled infeasible but lies in a proved cell"


def test_the_sampler_s_rate_violations_lie_in_open_cells(small_rate: tuple) -> None:
    wrong, result = small_rate
    report = certify(wrong, 500, rate_samples=2000, seed=3)
    broken = [b.rate_state for b in report.barriers if b.rate_ratio > 1.0 + 1e-6]
    assert broken, "the sampler finds the false rate bound too"
    closed = [f for f in result.leaves if f.verdict == "P"]
    lo, hi = np.array([f.lo for f in closed]), np.array([f.hi for f in closed])
    for x in broken:
        assert not np.all((lo <= x) & (x <= hi), axis=1).any(), f"{x} lies in a proved cell"
