import math

import pytest

from uav_payload_env.params import UAVParams


def test_defaults_are_the_papers_values():
    p = UAVParams()
    assert (p.m, p.I_xx, p.I_yy, p.I_zz, p.g, p.m_p, p.l) == (2.0, 0.04, 0.04, 0.03, 9.81, 0.4, 2.0)
    assert (p.C_d_v, p.C_d_p) == (0.1875, 0.0122)
    assert p.wind == (2.0, 1.0, 0.0)
    assert p.hover_thrust == pytest.approx(-2.4 * 9.81)


def test_frozen():
    with pytest.raises(AttributeError):
        UAVParams().m = 3.0


@pytest.mark.parametrize("field", ["m", "I_xx", "I_yy", "I_zz", "m_p", "l"])
@pytest.mark.parametrize("value", [0.0, -1.0, math.nan, math.inf])
def test_non_positive_or_non_finite_rejected(field, value):
    with pytest.raises(ValueError, match=field):
        UAVParams(**{field: value})


@pytest.mark.parametrize("field", ["g", "C_d_v", "C_d_p"])
def test_negative_rejected(field):
    with pytest.raises(ValueError, match=field):
        UAVParams(**{field: -0.1})
    UAVParams(**{field: 0.0})  # zero gravity or zero drag is a valid experiment


@pytest.mark.parametrize("wind", [(1.0, 2.0), (math.nan, 0.0, 0.0), "abc", None])
def test_bad_wind_rejected(wind):
    with pytest.raises(ValueError, match="wind"):
        UAVParams(wind=wind)


def test_non_number_rejected():
    with pytest.raises(ValueError, match="m_p"):
        UAVParams(m_p="heavy")


def test_inertia_triangle_inequality():
    with pytest.raises(ValueError, match="triangle"):
        UAVParams(I_xx=0.01, I_yy=0.01, I_zz=0.05)


def test_replace_validates():
    assert UAVParams().replace(m_p=1.0).m_p == 1.0
    with pytest.raises(ValueError, match="l"):
        UAVParams().replace(l=0.0)
