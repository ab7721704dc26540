"""VFI rows (eqs. 5–7) and Lemma 1, on scalar distance dynamics."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vfi_drake.config import ConfigError
from vfi_drake.vfi import VfiGains, lemma1_condition, vfi_rows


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
