"""Eqs 1-4 of seed 000 against values worked by hand, and the Fig. 4 remark on the flat design."""

from __future__ import annotations

import math

import numpy as np
import pytest
from cormorant.config import ClampConfig
from cormorant.control.clamp import (
    ClampGeometry,
    feasibility,
    lateral_occupation,
    max_clampable_angle,
    phi,
    target_gap,
    theta_max,
    theta_max_map,
)

# d_eff = 0.08 m, beta = 15 deg (tan = 0.267949), l = 0.15 m, w = 0.06 m
SHOVEL = ClampGeometry(0.08, math.radians(15.0), 0.15, 0.06)
FLAT = SHOVEL.flat


def test_eq1_lateral_occupation_by_hand() -> None:
    # (0.15 - 0.05) * 0.267949 + 0.06 * sin(20 deg) - 0.02 = 0.026795 + 0.020521 - 0.02
    d = lateral_occupation(SHOVEL, 0.05, -0.02, math.radians(20))
    assert float(d) == pytest.approx(0.0273161, abs=1e-6)
    # beta = 0 (eq 4): 0.06 * sin(20 deg) - 0.02
    assert float(lateral_occupation(FLAT, 0.05, 0.02, math.radians(-20))) == pytest.approx(
        0.0005212, abs=1e-6
    )


def test_eq2_theta_max_by_hand() -> None:
    # atan((0.08 - 0.02 + 0.10 * 0.267949) / 0.15) = atan(0.578633) = 0.524560 rad
    assert float(theta_max(SHOVEL, -0.05, 0.02)) == pytest.approx(0.524560, abs=1e-5)
    # centre: atan((0.08 + 0.15 * 0.267949) / 0.15) = 38.70 deg (the paper's "38 deg")
    assert math.degrees(float(theta_max(SHOVEL, 0.0, 0.0))) == pytest.approx(38.70, abs=0.01)
    # eq 4, flat: atan(0.08 / 0.15) = 28.07 deg
    assert math.degrees(float(theta_max(FLAT, 0.0, 0.0))) == pytest.approx(28.07, abs=0.01)
    # the max{0, .} clamp: an offset beyond d_eff leaves no angle at all
    assert float(theta_max(FLAT, 0.0, 0.12)) == 0.0


def test_eq3_phi_and_feasibility_by_hand() -> None:
    th = math.radians(20)  # 0.349066 rad
    p = float(phi(SHOVEL, 0.05, 0.02, th))
    # max(0.027316 - 0.08, 0.349066 - 0.524560) = max(-0.052684, -0.175494)
    assert p == pytest.approx(-0.052684, abs=1e-5)
    f = feasibility(0.05, 0.02, th, SHOVEL)
    assert f.feasible and f.theta_max_rad == pytest.approx(0.524560, abs=1e-5)
    # 35 deg at the same offset: the angle term is positive -> infeasible
    f = feasibility(0.05, 0.02, math.radians(35), SHOVEL)
    assert not f.feasible and f.phi_m == pytest.approx(math.radians(35) - 0.524560, abs=1e-5)
    # the flat clamper at the centre takes 25 deg but not 30 deg (theta_max 28.07 deg)
    assert feasibility(0, 0, math.radians(25), FLAT).feasible
    assert not feasibility(0, 0, math.radians(30), FLAT).feasible


def test_flat_design_wins_only_beyond_l() -> None:
    """Fig. 4 remark: beta = 0 allows more only when |x| > l (l - |x| < 0 in eq 2)."""
    xs = np.linspace(-0.3, 0.3, 121)
    for y in (0.0, 0.02, 0.05):
        sh, fl = theta_max(SHOVEL, xs, y), theta_max(FLAT, xs, y)
        beyond = np.abs(xs) > SHOVEL.l_m + 1e-9
        within = np.abs(xs) < SHOVEL.l_m - 1e-9
        assert np.all(fl[beyond] >= sh[beyond]) and np.any(fl[beyond] > sh[beyond])
        assert np.all(sh[within] > fl[within])
    # at |x| = l both designs agree exactly
    assert float(theta_max(SHOVEL, 0.15, 0.01)) == pytest.approx(float(theta_max(FLAT, 0.15, 0.01)))


def test_max_clampable_angle_is_the_boundary_of_phi() -> None:
    xs, ys = np.meshgrid(np.linspace(-0.2, 0.2, 9), np.linspace(-0.1, 0.1, 7))
    a = max_clampable_angle(SHOVEL, xs, ys)
    ok = np.isfinite(a)
    assert ok.any()
    assert np.all(phi(SHOVEL, xs[ok], ys[ok], np.maximum(a[ok] - 1e-6, 0)) <= 1e-9)
    assert np.all(phi(SHOVEL, xs[ok], ys[ok], a[ok] + 1e-3) > 0)
    _, _, m = theta_max_map(SHOVEL, 0.2, 41)
    assert m.shape == (41, 41) and float(m[20, 20]) == pytest.approx(float(theta_max(SHOVEL, 0, 0)))


def test_target_gap_from_measured_gear() -> None:
    cfg = ClampConfig()
    gap, outer = target_gap(0.18, 0.01, cfg)
    assert outer == pytest.approx(0.20)
    assert gap == pytest.approx(0.20 - cfg.squeeze_m)
    # a gear wider than the open jaws is clipped to the travel
    assert target_gap(0.5, 0.01, cfg)[0] == cfg.gap_open_m
    g = ClampGeometry.from_config(cfg)
    assert g.beta_rad == pytest.approx(math.radians(cfg.beta_deg))
    assert ClampGeometry.from_config(cfg, flat=True).beta_rad == 0.0
