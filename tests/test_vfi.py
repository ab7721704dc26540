"""VFI rows (eqs. 5–7) and Lemma 1, on scalar distance dynamics."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vfi_drake.core.config import ConfigError
from vfi_drake.core.vfi import VfiGains, lemma1_condition, vfi_rows


def test_gains_validation():
    with pytest.raises(ConfigError, match="eta1² − 4·eta2"):
        VfiGains(eta1=1.0, eta2=0.3)
    with pytest.raises(ConfigError, match="eta = -1"):
        VfiGains(eta=-1.0)
    with pytest.raises(ConfigError, match="eta2 = 0"):
        VfiGains(eta2=0.0)


def test_row_forms():
    g = VfiGains(eta=0.5, eta1=2.0, eta2=0.5)
    J = np.array([[1.0, 2.0]])
    D, Ds = np.array([0.3]), np.array([0.1])
    A, b = vfi_rows(1, "keep_out", D, Ds, J, g)
    assert np.allclose(A, -J) and np.allclose(b, 0.5 * 0.2)  # eq. (5)
    A, b = vfi_rows(1, "keep_in", D, Ds, J, g)
    assert np.allclose(A, J) and np.allclose(b, -0.5 * 0.2)  # eq. (7)
    A, b = vfi_rows(2, "keep_out", D, Ds, J, g, rate=np.array([-0.1]), bias=np.array([0.05]))
    assert np.allclose(b, 2.0 * -0.1 + 0.5 * 0.2 + 0.05)  # eq. (6)
    A, b = vfi_rows(2, "keep_in", D, Ds, J, g, rate=np.array([-0.1]), bias=np.array([0.05]))
    assert np.allclose(A, J) and np.allclose(b, -(2.0 * -0.1 + 0.5 * 0.2 + 0.05))
    A, b = vfi_rows(1, "keep_out", D, Ds, J, g, zeta=np.array([-0.02]))
    assert np.allclose(b, 0.1 - 0.02)
    with pytest.raises(ValueError, match="order"):
        vfi_rows(3, "keep_out", D, Ds, J, g)
    with pytest.raises(ValueError, match="rate"):
        vfi_rows(2, "keep_out", D, Ds, J, g)


@settings(max_examples=60, deadline=None)
@given(
    d0=st.floats(0.01, 1.0),
    ratio=st.floats(-0.99, 0.99),
    eta1=st.floats(0.5, 5.0),
    frac=st.floats(0.05, 0.95),
)
def test_lemma1_worst_case_never_reaches_the_boundary(d0, ratio, eta1, frac):
    """Lemma 1: with η₁² > 4η₂, d̃₀ > 0 and η₁ ≥ 2|ḋ₀|/d̃₀, the worst case allowed by eq. (6)
    (equality: d̈̃ = −η₁ḋ̃ − η₂d̃) keeps d̃ > 0 for all time."""
    eta2 = frac * eta1**2 / 4
    rate0 = ratio * eta1 * d0 / 2  # |ḋ₀| ≤ η₁ d̃₀ / 2
    assert lemma1_condition(np.array([d0]), np.array([0.0]), np.array([rate0]), eta1)[0]
    disc = np.sqrt(eta1**2 - 4 * eta2)
    r1, r2 = (-eta1 + disc) / 2, (-eta1 - disc) / 2
    c1, c2 = rate0 - d0 * r2, d0 * r1 - rate0
    t = np.linspace(0, 60, 4000)
    d = (c1 * np.exp(r1 * t) + c2 * np.exp(r2 * t)) / (r1 - r2)
    assert np.all(d > -1e-12)
    # And the closed form is the solution of the ODE (spot check with a fine integration).
    x, xd, dt = d0, rate0, 1e-4
    for _ in range(int(1.0 / dt)):
        xd += dt * (-eta1 * xd - eta2 * x)
        x += dt * xd
    assert abs(x - d[np.searchsorted(t, 1.0)]) < 5e-3 * max(d0, 1e-3) + 2e-4


def test_lemma1_condition_flags_fast_approach():
    assert not lemma1_condition(np.array([0.1]), np.array([0.0]), np.array([-1.0]), 1.5)[0]
    assert not lemma1_condition(np.array([-0.1]), np.array([0.0]), np.array([0.0]), 1.5)[0]
    # keep-in rows measure the error the other way
    assert lemma1_condition(np.array([0.1]), np.array([0.3]), np.array([0.0]), 1.5, keep_in=True)[0]


def _lower_bound_on_ddot(order_side, g, D, Ds, rate, bias=0.0):
    """The D̈ the row demands (keep out: D̈ ≥ value; keep in: D̈ ≤ value), J = 1."""
    A, b = vfi_rows(2, order_side, np.array([D]), np.array([Ds]), np.array([[1.0]]), g,
                    rate=np.array([rate]), bias=np.array([bias]))
    # keep out: −u ≤ b → D̈ = u + bias ≥ bias − b; keep in: u ≤ b → D̈ ≤ b + bias
    return float(bias - b[0]) if order_side == "keep_out" else float(b[0] + bias)


def test_braking_bound_only_outside_the_fast_mode_region():
    g = VfiGains(eta1=1.5, eta2=0.3)
    paper = VfiGains(eta1=1.5, eta2=0.3, braking=False)
    rf = g.fast_root
    assert np.isclose(rf**2 + g.eta1 * rf + g.eta2, 0.0) and rf < -0.75
    d = 0.2
    # Inside {Ḋ ≥ r_f D̃} (which contains Lemma 1's premise) the rows are the paper's.
    for rate in np.linspace(rf * d + 1e-9, 0.3, 25):
        assert np.isclose(_lower_bound_on_ddot("keep_out", g, d, 0.0, rate),
                          _lower_bound_on_ddot("keep_out", paper, d, 0.0, rate))
    # At the edge, continuous (the braking bound is r_f² D̃/2, the VFI's r_f² D̃).
    edge = rf * d
    assert np.isclose(_lower_bound_on_ddot("keep_out", g, d, 0.0, edge - 1e-9),
                      _lower_bound_on_ddot("keep_out", paper, d, 0.0, edge), atol=1e-6)
    # Far outside: the stopping deceleration Ḋ²/(2D̃), stronger than eq. (6)'s.
    rate = -2.0
    assert np.isclose(_lower_bound_on_ddot("keep_out", g, d, 0.0, rate, bias=0.4), rate**2 / (2 * d))
    assert _lower_bound_on_ddot("keep_out", paper, d, 0.0, rate) < rate**2 / (2 * d)
    # Keep in: mirrored (D below D_safe, rising fast).
    lim = _lower_bound_on_ddot("keep_in", g, 1.0, 1.2, 2.0, bias=-0.1)
    assert np.isclose(lim, -(2.0**2) / (2 * 0.2))
    # Already unsafe (D̃ ≤ 0): no braking term (the VFI pushes back as in the paper).
    assert np.isclose(_lower_bound_on_ddot("keep_out", g, -0.1, 0.0, -2.0),
                      _lower_bound_on_ddot("keep_out", paper, -0.1, 0.0, -2.0))


@settings(max_examples=40, deadline=None)
@given(d0=st.floats(0.01, 1.0), speed=st.floats(0.0, 20.0), eta1=st.floats(0.5, 5.0), frac=st.floats(0.05, 0.95))
def test_braking_bound_stops_any_approach_before_the_boundary(d0, speed, eta1, frac):
    """With the braking bound the worst case the row allows (equality) never crosses the boundary,
    however fast the start — where eq. (6) alone does once |Ḋ₀| is beyond Lemma 1's premise."""
    g = VfiGains(eta1=eta1, eta2=frac * eta1**2 / 4)
    x, xd, dt = d0, -speed * d0, 1e-3
    for _ in range(2000):
        xdd = _lower_bound_on_ddot("keep_out", g, x, 0.0, xd)
        # The bound held over a 1 ms step (exact for constant acceleration).
        x_new = x + dt * xd + 0.5 * dt**2 * xdd
        xd += dt * xdd
        x = x_new
        assert x > -1e-9 * d0


def test_compiled_rhs_equals_the_numpy_expression():
    """vfi_rhs's compiled loop (1-D contiguous float rows) gives the numpy expression's bits: the
    same rows as strided views take the numpy path. Braking rows (second order) fall back."""
    from vfi_drake.core.vfi import vfi_rhs as rhs

    rng = np.random.default_rng(3)
    gains = VfiGains()

    def strided(x):
        out = np.repeat(x, 2)[::2]
        assert not out.flags.c_contiguous
        return out

    braking_met = 0
    for _ in range(200):
        n = int(rng.integers(2, 20))  # a strided view of one element is contiguous
        keep_in = rng.random(n) < 0.5
        D, rate, bias = rng.normal(size=n), rng.normal(size=n), rng.normal(size=n)
        D[rng.random(n) < 0.1] = 0.0
        for order, dt in ((1, 0.0), (1, 0.02), (2, 0.0)):
            kw = dict(rate=rate, bias=bias, dt=dt)
            fast = rhs(order, keep_in, D, gains, **kw)
            slow = rhs(order, strided(keep_in), strided(D), gains, rate=strided(rate), bias=strided(bias), dt=dt)
            np.testing.assert_array_equal(fast, slow)
        sigma = np.where(keep_in, -1.0, 1.0)
        braking_met += bool(((sigma * D > 0) & (sigma * rate < gains.fast_root * sigma * D)).any())
    assert braking_met > 20  # the numpy fallback was exercised too
