"""Tests of evac/model/stability.py: leapfrog limits of the model's spring-dashpots."""
import dataclasses
import math
import warnings

import numpy as np
import pytest

from evac.model.params import ModelParams, ParameterError
from evac.model.stability import check_dt, leapfrog_limit, oscillator_limits, stable_dt

P = ModelParams()


def test_default_limits_hand_values():
    lim = stable_dt(P)
    # contact: m/2 = 30, w = sqrt(9180/30) = 17.4929, z = 1100/(2 sqrt(9180*30)) = 1.04805
    #   (2/w)(sqrt(1+z^2) - z) = 0.114332 * 0.400539 = 0.045795
    assert lim["contact"] == pytest.approx(0.045795, rel=1e-4)
    # wall: m = 60, w = 12.3693, z = 0.741019 -> 0.161691 * 0.503576 = 0.081425
    assert lim["wall"] == pytest.approx(0.081425, rel=1e-4)
    # squeezed by 6: k = 55080, c = 6600, m = 60: w = 30.2985, z = 1.81508 -> 0.016979
    assert lim["squeezed"] == pytest.approx(0.016979, rel=1e-4)
    # pseudo: w = sqrt(7.5) = 2.73861, z = 3.39/(2 sqrt(27000)) = 0.0103154 -> 0.72280
    assert lim["pseudo"] == pytest.approx(0.72280, rel=1e-4)
    # tangential contact: w = sqrt(409/30) = 3.69233, z = 247/(2 sqrt(12270)) = 1.11493
    assert lim["contact_tangential"] == pytest.approx(0.20733, rel=1e-4)
    assert lim["governing"] == "squeezed"
    assert lim["min"] == lim["squeezed"]
    assert lim["min"] > 0.01                      # the paper's dt = 0.01 is stable
    # n_contacts = 4: k = 36720, c = 4400 -> w = 24.7386, z = 1.48216 -> 0.080845 * 0.305798
    assert stable_dt(P, n_contacts=4)["squeezed"] == pytest.approx(0.024722, rel=1e-4)
    # options drop springs that do not exist
    lim0 = stable_dt(dataclasses.replace(P, pseudo=False, friction_coefficient=0.0))
    assert "pseudo" not in lim0 and "contact_tangential" not in lim0


def test_limit_special_cases():
    assert leapfrog_limit(0.0, 1100.0, 60.0) == pytest.approx(120.0 / 1100.0)   # 2m/c
    assert leapfrog_limit(9180.0, 0.0, 30.0) == pytest.approx(2.0 / math.sqrt(306.0))
    assert leapfrog_limit(0.0, 0.0, 60.0) == math.inf
    s, v = oscillator_limits(9180.0, 1100.0, 30.0)
    assert v == pytest.approx(60.0 / 1100.0) and s < v


def _leapfrog_amplitude(k, c, m, dt, steps):
    """YADE's scheme: F from x and the half-step v; v += F/m dt; x += v dt."""
    x, v = 0.01, 0.01
    amp = []
    for _ in range(steps):
        f = -k * x - c * v
        v += f / m * dt
        x += v * dt
        amp.append(abs(x) + abs(v) * dt)
        if amp[-1] > 1e6:                      # clearly unstable: stop before overflow
            break
    return np.array(amp)


@pytest.mark.parametrize("k,c,m", [(9180.0, 1100.0, 30.0),      # contact pair
                                   (6 * 9180.0, 6 * 1100.0, 60.0),  # squeezed
                                   (450.0, 3.39, 60.0),         # pseudo, nearly undamped
                                   (0.0, 1100.0, 60.0)])        # viscous only
def test_leapfrog_bounded_below_growing_above(k, c, m):
    lim = leapfrog_limit(k, c, m)
    below = _leapfrog_amplitude(k, c, m, 0.97 * lim, 3000)
    above = _leapfrog_amplitude(k, c, m, 1.03 * lim, 3000)
    assert below[-100:].max() <= below[:10].max() * 1.0001
    assert above[-1] > 1e3 * above[:10].max()


def test_check_dt():
    lim = check_dt(0.01, P)
    assert lim["min"] == pytest.approx(0.016979, rel=1e-4)
    with pytest.raises(ParameterError) as err:
        check_dt(0.02, P)
    msg = str(err.value)
    assert "0.01697 s" in msg and "squeezed" in msg   # the limit 0.016979 s rounded down (it passes itself)
    assert "--dt <= 0.016" in msg and "--set allow_unstable_dt=true" in msg
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        check_dt(0.02, P, allow_unstable=True)
    assert len(w) == 1 and "squeezed" in str(w[0].message)
    # the pseudo-spring limit governs when the contact is soft
    soft = dataclasses.replace(P, kn=1.0, cn=0.0, ks=0.0, cs=0.0)
    with pytest.raises(ParameterError, match="'pseudo'"):
        check_dt(0.8, soft)
