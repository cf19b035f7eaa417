"""The port-Hamiltonian forms of physical_forms.py against the direct vector fields of models.py.

At random states strictly inside the domain (s in (-L/2, L/2), p_cap and p_rod in (0, P), any v,
any spool input u of either sign, including 0), for random non-dimensional parameters
θ* = (D*, A*, P*) with D* in [1e-4, 10], A* in (0.05, 1], P* in [1e-3, 1], and for the
experimental θ of physics.md §2:

- F ∇H + g Q equals dx/dt of the model, with x = (s, p_m, p_cap, p_rod), p_m = M v (so
  dp_m/dt = M dv/dt); for the volume form x = (s, p_m, V~_cap, V~_rod) of Proposition 6;
- ∇H equals jax.grad of the form's energy function;
- F = J - R with J skew-symmetric (the corrected J23, J24 of physics.md §6) and
  R = diag(0, D, 0, 0) >= 0, and g is the documented port matrix;
- passivity: ∇H · F ∇H = -D v^2, and ∇H · dx/dt = -D v^2 + y · Q with the port output
  y = g^T ∇H = (p~_cap, -p~_rod) for the proposed model, as in `models.proposed_power`;
- the proposed energy in velocity, in momentum and in compressed volumes is one function.

Tolerances: RTOL = 1e-12 relative to a natural scale of each component, the sum of the
magnitudes of the terms that make it up (so that a cancellation does not demand more than
float64 gives). Both pressure forms carry the pressure offset by the bulk modulus (b + p in the
conventional form, p~ = b~ - b = b sqrt(1 + 2p/b) - b in the proposed one), so p~ is rounded
to about eps b, not eps p~, and the force to about eps b (A_cap + A_rod): where a quantity is
computed from such a p~, |p~| + b stands for p~ in its scale.
"""

from __future__ import annotations

import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import cylsweep as cs
from cylsweep.model import equations as models
from cylsweep.model import physical_forms as pf

RTOL = 1e-12
KINDS = ("star", "experiment")
FORM_NAMES = ("conventional", "proposed", "volume")
FORMS = {
    "conventional": (pf.conventional_form, pf.conventional_energy),
    "proposed": (pf.proposed_form, pf.proposed_energy_momentum),
    "volume": (pf.volume_form, pf.volume_energy),
}
VOLUME = models.VolumeForm("proposed")
SETTINGS = settings(max_examples=50, deadline=None)


class Point(NamedTuple):
    theta: cs.Theta
    s: float
    v: float
    p_cap: float
    p_rod: float
    u: float


def _float_leaves(theta: cs.Theta) -> cs.Theta:
    """θ with float64 array leaves, so the jitted evaluation below compiles once per form."""
    return jax.tree.map(lambda a: jnp.asarray(a, dtype=float), theta)


_fraction = st.floats(1e-9, 1 - 1e-9)  # strictly inside (0, 1)


def _signed(bound: float) -> Any:
    """0, or a value of either sign with magnitude in [1e-30, bound].

    The lower bound keeps products such as D v^2 clear of subnormal numbers, which XLA on CPU
    flushes to zero (numpy does not).
    """
    return st.one_of(st.just(0.0), st.floats(1e-30, bound), st.floats(-bound, -1e-30))


@st.composite
def points(draw: Any, kind: str) -> Point:
    if kind == "star":
        theta = cs.ThetaStar(
            10 ** draw(st.floats(-4, 1)),
            draw(st.floats(0.05, 1, exclude_min=True)),
            10 ** draw(st.floats(-3, 0)),
        ).as_theta()
    else:
        theta = cs.EXPERIMENT_THETA
    sc = cs.scales(theta)
    L, P = float(theta.L), float(theta.P)
    return Point(
        theta=_float_leaves(theta),
        s=L * (draw(_fraction) - 0.5),
        v=draw(_signed(10.0)) * float(sc.velocity),
        p_cap=P * draw(_fraction),
        p_rod=P * draw(_fraction),
        u=draw(_signed(1.0)) * float(sc.input),
    )


@functools.partial(jax.jit, static_argnums=0)
def _evaluate(name: str, s, v, p_cap, p_rod, u, theta) -> dict:
    """Everything one form gives at one state, next to the model's direct vector field."""
    form, energy = FORMS[name]
    M = theta.M
    if name == "volume":
        y = VOLUME.encode(models.State(s, v, p_cap, p_rod), theta)
        x = (s, M * v, y[2], y[3])
        decoded = VOLUME.decode(y, theta)
        q = pf.flows((s, M * v, decoded.p_cap, decoded.p_rod), u, theta)
        direct = VOLUME.rates(y, u, theta)
    else:
        x = (s, M * v, p_cap, p_rod)
        q = pf.flows(x, u, theta)
        direct = models.state_rates(name, models.State(s, v, p_cap, p_rod), u, theta)
    phys = form(x, theta)
    x_array = jnp.stack(x)
    return {
        "F": phys.F,
        "grad_H": phys.grad_H,
        "g": phys.g,
        "q": q,
        "rates": phys.rates(q),
        "port": phys.port_output(),
        "direct": jnp.stack([direct[0], M * direct[1], direct[2], direct[3]]),
        "autodiff": jax.grad(energy)(x_array, theta),
        "energy": energy(x_array, theta),
    }


def evaluate(name: str, pt: Point) -> dict:
    out = _evaluate(name, pt.s, pt.v, pt.p_cap, pt.p_rod, pt.u, pt.theta)
    return {k: np.asarray(a) for k, a in out.items()}


def parameters(pt: Point) -> dict[str, float]:
    return {
        k: float(getattr(pt.theta, k)) for k in ("M", "D", "L", "A_cap", "A_rod", "b", "C", "P")
    }


def numpy_pieces(pt: Point) -> dict[str, float]:
    """Volumes, moduli and compressed pressures by hand (physics.md §1, §5), for the scales."""
    th = parameters(pt)
    b = th["b"]
    pieces = {
        "V_cap": th["A_cap"] * (th["L"] / 2 + pt.s),
        "V_rod": th["A_rod"] * (th["L"] / 2 - pt.s),
    }
    for side, p in (("cap", pt.p_cap), ("rod", pt.p_rod)):
        root = np.sqrt(1 + 2 * p / b)
        pieces[f"b_{side}"] = b * root
        pieces[f"pt_{side}"] = 2 * p / (root + 1)  # b (sqrt(1 + 2p/b) - 1), without cancellation
        pieces[f"pt_{side}_scale"] = pieces[f"pt_{side}"] + b  # p~ = b~ - b is rounded to eps b
    return pieces


def assert_close(actual: Any, expected: Any, scale: Any, what: str) -> None:
    actual, expected, scale = np.asarray(actual), np.asarray(expected), np.asarray(scale)
    error = np.abs(actual - expected)
    assert np.all(np.isfinite(actual)), (what, actual)
    ratio = error / np.where(scale > 0, scale, 1.0)
    assert np.all(error <= RTOL * scale), (what, actual, expected, ratio)


def rates_scale(name: str, pt: Point, out: dict) -> np.ndarray:
    """Magnitude of the terms of each rate component of F ∇H + g Q."""
    th = parameters(pt)
    terms = np.abs(out["F"]) @ np.abs(out["grad_H"]) + np.abs(out["g"]) @ np.abs(out["q"])
    terms[1] += th["D"] * abs(pt.v) + (th["A_cap"] + th["A_rod"]) * (th["b"] + th["P"])
    return terms


def grad_scale(name: str, pt: Point) -> np.ndarray:
    """Magnitude of the terms of each component of ∇H."""
    th = parameters(pt)
    n = numpy_pieces(pt)
    if name == "conventional":
        ds = th["A_cap"] * (th["b"] + pt.p_cap) + th["A_rod"] * (th["b"] + pt.p_rod)
        return np.array([ds, abs(pt.v), n["V_cap"], n["V_rod"]])
    ds = (th["A_cap"] * n["pt_cap"] ** 2 + th["A_rod"] * n["pt_rod"] ** 2) / (2 * th["b"])
    if name == "proposed":  # from p~ = b~ - b, rounded to eps b
        ds_rounding = (
            th["A_cap"] * n["pt_cap"] * n["pt_cap_scale"]
            + th["A_rod"] * n["pt_rod"] * n["pt_rod_scale"]
        ) / th["b"]
        return np.array(
            [
                ds + ds_rounding,
                abs(pt.v),
                n["V_cap"] * n["pt_cap_scale"] / n["b_cap"],
                n["V_rod"] * n["pt_rod_scale"] / n["b_rod"],
            ]
        )
    return np.array([ds, abs(pt.v), n["pt_cap"], n["pt_rod"]])


# --- rates ---------------------------------------------------------------------------------


@pytest.mark.parametrize("name", FORM_NAMES)
@pytest.mark.parametrize("kind", KINDS)
@SETTINGS
@given(data=st.data())
def test_form_rates_equal_direct_vector_field(kind, name, data):
    """conventional/proposed form vs models.state_rates; volume form vs VolumeForm.rates."""
    pt = data.draw(points(kind))
    out = evaluate(name, pt)
    assert_close(out["rates"], out["direct"], rates_scale(name, pt, out), f"{name} rates")
    # ds/dt = v in every form: the momentum enters as p_m / M.
    assert out["rates"][0] == pytest.approx(pt.v, rel=RTOL, abs=0.0)


@pytest.mark.parametrize("kind", KINDS)
@SETTINGS
@given(data=st.data())
def test_valve_flows_have_the_sign_of_u(kind, data):
    """Q = (Q_cap, Q_rod) of the forms: both with the sign of u, both exactly 0 at u = 0."""
    pt = data.draw(points(kind))
    q = evaluate("proposed", pt)["q"]
    if pt.u == 0:
        assert np.all(q == 0)
    else:
        assert np.all(np.sign(q) == np.sign(pt.u)), (pt.u, q)


# --- gradient ------------------------------------------------------------------------------


@pytest.mark.parametrize("name", FORM_NAMES)
@pytest.mark.parametrize("kind", KINDS)
@SETTINGS
@given(data=st.data())
def test_grad_h_equals_autodiff_of_energy(kind, name, data):
    pt = data.draw(points(kind))
    out = evaluate(name, pt)
    assert_close(out["grad_H"], out["autodiff"], grad_scale(name, pt), f"{name} grad H")


# --- structure -----------------------------------------------------------------------------


def expected_structure(name: str, pt: Point) -> tuple[np.ndarray, np.ndarray]:
    """J and g by hand: eq. (3), eq. (9)/(12) with J23, J24 as corrected in physics.md §6, (10)."""
    th = parameters(pt)
    n = numpy_pieces(pt)
    b = th["b"]
    if name == "conventional":
        j23, j24 = b * th["A_cap"] / n["V_cap"], -b * th["A_rod"] / n["V_rod"]
        g3, g4 = b / n["V_cap"], -b / n["V_rod"]
    elif name == "proposed":
        j23 = b * (1 + 2 * pt.p_cap / b) * th["A_cap"] / n["V_cap"]
        j24 = -b * (1 + 2 * pt.p_rod / b) * th["A_rod"] / n["V_rod"]
        g3, g4 = n["b_cap"] / n["V_cap"], -n["b_rod"] / n["V_rod"]
    else:
        j23, j24 = th["A_cap"], -th["A_rod"]
        g3, g4 = 1.0, -1.0
    J = np.zeros((4, 4))
    J[0, 1], J[1, 2], J[1, 3] = 1.0, j23, j24
    J = J - J.T
    g = np.zeros((4, 2))
    g[2, 0], g[3, 1] = g3, g4
    return J, g


@pytest.mark.parametrize("name", FORM_NAMES)
@pytest.mark.parametrize("kind", KINDS)
@SETTINGS
@given(data=st.data())
def test_structure_is_skew_minus_damping(kind, name, data):
    pt = data.draw(points(kind))
    out = evaluate(name, pt)
    F, g = out["F"], out["g"]
    assert F.shape == (4, 4)
    assert g.shape == (4, 2)
    D = parameters(pt)["D"]
    J = (F - F.T) / 2
    R = -(F + F.T) / 2
    size = np.max(np.abs(F))
    np.testing.assert_array_equal(J, -J.T)
    np.testing.assert_allclose(R, np.diag([0.0, D, 0.0, 0.0]), rtol=RTOL, atol=RTOL * size)
    assert np.min(np.linalg.eigvalsh(R)) >= -RTOL * size
    np.testing.assert_allclose(J - R, F, rtol=0, atol=RTOL * size)
    J_expected, g_expected = expected_structure(name, pt)
    np.testing.assert_allclose(J, J_expected, rtol=1e-12, atol=0)
    np.testing.assert_allclose(g, g_expected, rtol=1e-12, atol=0)


# --- passivity -----------------------------------------------------------------------------


@pytest.mark.parametrize("name", FORM_NAMES)
@pytest.mark.parametrize("kind", KINDS)
@SETTINGS
@given(data=st.data())
def test_passivity(kind, name, data):
    """∇H · F ∇H = -D v^2 and ∇H · dx/dt = -D v^2 + y · Q with y = g^T ∇H."""
    pt = data.draw(points(kind))
    out = evaluate(name, pt)
    th = parameters(pt)
    F, grad, g, q = out["F"], out["grad_H"], out["g"], out["q"]
    dissipated = th["D"] * pt.v**2
    internal = np.abs(grad) @ np.abs(F) @ np.abs(grad)
    assert_close(grad @ F @ grad, -dissipated, internal, f"{name} grad.F.grad")
    port = out["port"]
    assert_close(port, g.T @ grad, np.abs(g.T) @ np.abs(grad), f"{name} port output")
    supplied_scale = np.abs(port) @ np.abs(q)
    assert_close(
        grad @ out["rates"],
        -dissipated + port @ q,
        internal + np.abs(grad) @ np.abs(g) @ np.abs(q) + supplied_scale,
        f"{name} dH/dt",
    )


@pytest.mark.parametrize("kind", KINDS)
@SETTINGS
@given(data=st.data())
def test_port_outputs(kind, data):
    """y = (p~_cap, -p~_rod) for both proposed forms, (-b, +b) for eq. (3)."""
    pt = data.draw(points(kind))
    theta = pt.theta
    pt_cap = float(models.compressed_pressure(pt.p_cap, theta))
    pt_rod = float(models.compressed_pressure(pt.p_rod, theta))
    assert pt_cap > 0 and pt_rod > 0
    expected = np.array([pt_cap, -pt_rod])
    n = numpy_pieces(pt)
    for name in ("proposed", "volume"):
        port = evaluate(name, pt)["port"]
        assert_close(port, expected, [n["pt_cap_scale"], n["pt_rod_scale"]], f"{name} port")
    b = parameters(pt)["b"]
    assert_close(evaluate("conventional", pt)["port"], [-b, b], [b, b], "conventional port")


@pytest.mark.parametrize("kind", KINDS)
@SETTINGS
@given(data=st.data())
def test_proposed_energy_balance_matches_proposed_power(kind, data):
    """dH/dt = -D v^2 + p~_cap Q_cap - p~_rod Q_rod, by the form and along the model itself."""
    pt = data.draw(points(kind))
    theta = pt.theta
    th = parameters(pt)
    x = models.State(pt.s, pt.v, pt.p_cap, pt.p_rod)
    dissipated, supplied = (float(a) for a in models.proposed_power(x, pt.u, theta))
    assert dissipated == pytest.approx(th["D"] * pt.v**2, rel=RTOL, abs=0.0)
    out = evaluate("proposed", pt)
    grad, rates, q = out["grad_H"], out["rates"], out["q"]
    term_scale = np.abs(grad) @ np.abs(rates) + np.abs(out["port"]) @ np.abs(q) + dissipated
    assert_close(grad @ rates, -dissipated + supplied, term_scale, "form dH/dt")
    # Along the model's own vector field (state in velocity), by forward-mode differentiation.
    direct = models.state_rates("proposed", x, pt.u, theta)
    _, dh_dt = jax.jvp(
        lambda *y: models.proposed_energy(models.State(*y), theta),
        tuple(jnp.asarray(c, dtype=float) for c in x),
        tuple(jnp.asarray(c, dtype=float) for c in direct),
    )
    # The model's force uses p, the energy uses p~ = b~ - b (rounded to eps b): hence b in scale.
    force = th["D"] * abs(pt.v) + (th["A_cap"] + th["A_rod"]) * (th["b"] + th["P"])
    assert_close(
        float(dh_dt), -dissipated + supplied, term_scale + abs(pt.v) * force, "model dH/dt"
    )


# --- energy --------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", KINDS)
@SETTINGS
@given(data=st.data())
def test_proposed_energy_in_all_coordinates(kind, data):
    """models.proposed_energy(s, v, ...) = proposed_energy_momentum(s, M v, ...) = volume_energy."""
    pt = data.draw(points(kind))
    theta = pt.theta
    M = parameters(pt)["M"]
    in_velocity = float(models.proposed_energy(models.State(pt.s, pt.v, pt.p_cap, pt.p_rod), theta))
    in_momentum = float(pf.proposed_energy_momentum((pt.s, M * pt.v, pt.p_cap, pt.p_rod), theta))
    in_volumes = float(evaluate("volume", pt)["energy"])
    assert in_velocity > 0
    assert in_momentum == pytest.approx(in_velocity, rel=RTOL, abs=0.0)
    # V~ = V p~ / b carries the rounding of p~ (eps b): H = ... + V p~^2 / (2b) moves by V p~ eps.
    n = numpy_pieces(pt)
    b = parameters(pt)["b"]
    fluid = sum(n[f"V_{k}"] * n[f"pt_{k}"] * n[f"pt_{k}_scale"] for k in ("cap", "rod")) / b
    assert_close(in_volumes, in_velocity, in_velocity + fluid, "energy in compressed volumes")
    # The kinetic part is M v^2 / 2 in both: removing the fluid (p = 0) leaves it.
    kinetic = float(pf.proposed_energy_momentum((pt.s, M * pt.v, 0.0, 0.0), theta))
    assert kinetic == pytest.approx(M * pt.v**2 / 2, rel=RTOL, abs=0.0)
