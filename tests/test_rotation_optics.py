"""Rotation parallax (§3.1): Eqs. 1-2 at oblique incidence against vector Snell's law."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from anaglyph_caustics import optics
from anaglyph_caustics.materials import Glasses, get_material


def _snell(d, normal, n1, n2):
    """Vector form of Snell's law (Heckbert), independent of the in-plane angles."""
    d = d / np.linalg.norm(d)
    nrm = normal / np.linalg.norm(normal)
    if d @ nrm > 0:  # the normal must face the incoming ray
        nrm = -nrm
    eta = n1 / n2
    ci = -d @ nrm
    k = 1 - eta**2 * (1 - ci**2)
    if k < 0:
        return None
    return eta * d + (eta * ci - math.sqrt(k)) * nrm


def _exit_by_vectors(alpha, n, phi):
    sun = np.array([math.sin(phi), 0.0, -math.cos(phi)])
    inside = _snell(sun, np.array([0.0, 0.0, 1.0]), 1.0, n)  # flat top, normal +z
    # facet of angle α: glass above the plane z = -x tan α, outward normal (-sin α, 0, -cos α)
    out = _snell(inside, np.array([-math.sin(alpha), 0.0, -math.cos(alpha)]), n, 1.0)
    if out is None:
        return math.nan
    return math.atan2(out[0], -out[2])


@given(st.floats(-math.radians(40), math.radians(40)), st.floats(1.3, 1.8),
       st.floats(-math.radians(8), math.radians(8)))
def test_oblique_eqs_1_2_agree_with_vector_snell(alpha, n, phi):
    want = _exit_by_vectors(alpha, n, phi)
    got = optics.oblique_exit_angle(alpha, n, phi)
    if math.isnan(want):
        assert math.isnan(got)
    else:
        assert abs(got - want) <= 1e-12


def test_normal_incidence_is_eqs_1_2():
    a = np.linspace(-0.6, 0.6, 13)
    n = 1.49
    np.testing.assert_allclose(optics.oblique_exit_angle(a, n, 0.0),
                               np.arcsin(n * np.sin(a)) - a, atol=1e-15)


def test_rotation_parallax_is_the_derivative():
    pmma = get_material("pmma")
    n_c, n_r, _ = Glasses().indices(pmma)
    a = np.linspace(0.0, math.radians(38), 20)
    h = 1e-6
    num = 0.0
    for n in (n_c, n_r):
        num = num + 0.5 * (np.tan(optics.oblique_exit_angle(a, n, h))
                           - np.tan(optics.oblique_exit_angle(a, n, -h))) / (2 * h)
    np.testing.assert_allclose(optics.rotation_parallax(a, n_c, n_r), num, rtol=1e-7)
    assert optics.rotation_parallax(0.0, n_c, n_r) == pytest.approx(1.0, abs=1e-15)
    assert (np.diff(optics.rotation_parallax(a, n_c, n_r)) > 0).all()


def test_alpha_for_rotation_inverts():
    n_c, n_r = 1.4975, 1.4893
    a = np.linspace(0.0, math.radians(35), 50)
    r = optics.rotation_parallax(a, n_c, n_r)
    np.testing.assert_allclose(optics.alpha_for_rotation(r, n_c, n_r, math.radians(35)), a,
                               atol=1e-10)
    assert math.isnan(optics.alpha_for_rotation(0.5, n_c, n_r, math.radians(35)))


def test_tilt_limit_is_where_total_reflection_starts():
    n = 1.4975
    assert optics.tilt_limit(0.0, n) == pytest.approx(math.pi / 2)  # a flat plate never
    for alpha in (0.2, 0.5, math.radians(40)):
        lim = optics.tilt_limit(alpha, n)
        assert not math.isnan(optics.oblique_exit_angle(alpha, n, lim - 1e-9))
        assert math.isnan(optics.oblique_exit_angle(alpha, n, lim + 1e-9))
    # the paper's remark: at the 40° design limit, a few degrees of tilt
    assert 2.0 < math.degrees(optics.tilt_limit(math.radians(40), n)) < 4.0
