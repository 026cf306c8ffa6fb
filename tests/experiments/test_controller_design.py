"""Section 3.6 loop design: stability, the thesis's figures where its text reproduces them,
and the bandwidth function against a closed form."""
from __future__ import annotations

import cmath
import json
import math

import control as ct
import numpy as np
import pytest

from experiments import controller_design as cd
from follow.cli import main

DT = cd.SAMPLE_TIME_S


@pytest.fixture(scope="module")
def report():
    return cd.design_report()


def test_sample_time_is_the_thesis_12_hz():
    assert DT == pytest.approx(1 / 12)


def test_backward_difference_plant_is_eq_3_6_5():
    G = cd.discrete_plant("backward_diff")
    num, den = (np.squeeze(a) for a in ct.tfdata(G[("alpha", "omega")]))
    # eq. 3.6.10: dt z/(z-1) + 0.75 dt^2 z^2/(z-1)^2 = (dt + 0.75 dt^2) z (z - 1/(1 + 0.75 dt)) / (z-1)^2
    assert num == pytest.approx([DT + 0.75 * DT**2, -DT, 0.0], abs=1e-15)
    assert den == pytest.approx([1.0, -2.0, 1.0], abs=1e-15)
    assert sorted(np.real(ct.zeros(G[("alpha", "omega")]))) == pytest.approx([0.0, 0.9412], abs=1e-4)
    num, den = (np.squeeze(a) for a in ct.tfdata(G[("tz", "v")]))  # eq. 3.6.8: -dt / (1 - z^-1)
    assert num == pytest.approx([-DT, 0.0]) and den == pytest.approx([1.0, -1.0])


def test_zero_order_hold_plant_has_one_more_sample_of_delay():
    num, den = (np.atleast_1d(np.squeeze(a)) for a in ct.tfdata(cd.discrete_plant("zoh")[("tz", "v")]))
    assert num == pytest.approx([-DT]) and den == pytest.approx([1.0, -1.0])


def test_every_designed_loop_is_closed_loop_stable(report):
    for name, loop in report["loops"].items():
        moduli = [abs(complex(re, im)) for re, im in loop["closed_loop_poles"]]
        assert loop["stable"] and max(moduli) < 1.0, name
        assert loop["phase_margin_deg"] > 0, name


def test_zoh_variants_are_stable_too(report):
    for name, loop in report["loops"].items():
        assert loop["zoh"]["stable"], name


def test_forward_pole_lands_at_the_thesis_z_0_893(report):
    # The thesis prints three decimals: +-0.0005 is the rounding interval of "0.893".
    poles = [complex(re, im) for re, im in report["loops"]["forward"]["closed_loop_poles"]]
    fastest = min(poles, key=abs)
    assert abs(fastest.imag) < 1e-12
    assert fastest.real == pytest.approx(0.893, abs=5e-4)
    # ... and the other pole nearly cancels the PI zero at 1 - tau_i dt / K1 = 0.9958 (figure 3.24)
    slow = max(poles, key=abs).real
    assert slow == pytest.approx(0.9958, abs=5e-4)
    assert report["loops"]["forward"]["phase_margin_deg"] == pytest.approx(91.7, abs=0.05)


def test_eq_3_6_7_read_literally_is_unstable(report):
    # K1 (tz + tau_i sum tz) with the table's signs puts the PI zero outside the unit circle.
    for name in ("forward_printed", "forward_printed_dt"):
        assert not report["variants"][name]["stable"], name


def test_crosstrack_cascade_reproduces_the_thesis_outer_loop(report):
    outer = report["loops"]["crosstrack_outer"]
    poles = [complex(re, im) for re, im in outer["closed_loop_poles"]]
    assert len(poles) == 2
    for pole in poles:
        assert pole.real == pytest.approx(0.80, abs=0.005) and abs(pole.imag) == pytest.approx(0.27, abs=0.005)
    assert outer["damping"] == pytest.approx(0.468, abs=0.0005)
    assert outer["phase_margin_deg"] == pytest.approx(52.3, abs=0.05)


def test_inner_loop_thesis_figures_are_those_of_dt_applied_twice(report):
    # The printed inner-loop figures do not follow from K3 = 3 on eq. 3.6.12 (pole 0.8);
    # they are exactly those of K3 dt^2 / (z - 1), see docs/control-design.md.
    (inner_pole,) = report["loops"]["orientation_inner"]["closed_loop_poles"]
    assert inner_pole == pytest.approx([0.8, 0.0])  # 1 / (1 + K3 dt) with the z = 0 plant zero
    hypothesis = report["variants"]["orientation_inner_dt_twice"]
    assert hypothesis["closed_loop_poles"][0][0] == pytest.approx(0.9792, abs=5e-5)
    assert hypothesis["phase_margin_deg"] == pytest.approx(89.4, abs=0.05)
    assert hypothesis["bandwidth_rad_s"] == pytest.approx(0.25, abs=0.005)


@pytest.mark.parametrize("pole", [0.3, 0.8, 0.893, 0.98])
@pytest.mark.parametrize("with_zero_at_origin", [False, True])
def test_bandwidth_matches_first_order_closed_form(pole, with_zero_at_origin):
    # H = (1 - p) / (z - p) (or times z, same magnitude): |H|^2 = (1-p)^2 / (1 - 2p cos(w dt) + p^2).
    # Setting |H| = g = 10^(-3/20) gives cos(w dt) = (1 + p^2 - (1-p)^2 / g^2) / (2p).
    num = [1 - pole, 0.0] if with_zero_at_origin else [1 - pole]
    H = ct.tf(num, [1.0, -pole], DT)
    g = 10 ** (-3 / 20)
    expected = math.acos((1 + pole**2 - (1 - pole) ** 2 / g**2) / (2 * pole)) / DT
    assert cd.closed_loop_bandwidth(H) == pytest.approx(expected, rel=1e-9)


def test_bandwidth_is_nan_when_the_gain_never_drops_3_db():
    assert math.isnan(cd.closed_loop_bandwidth(ct.tf([0.9], [1.0, 0.1], DT)))  # |H| rises towards Nyquist


def test_bandwidth_refuses_continuous_systems():
    with pytest.raises(ValueError):
        cd.closed_loop_bandwidth(ct.tf([1.0], [1.0, 1.0]))


@pytest.mark.parametrize("zeta, wn", [(0.468, 4.0), (0.87, 2.0), (0.2, 10.0)])
def test_damping_ratio_inverts_the_s_to_z_map(zeta, wn):
    s = complex(-zeta * wn, wn * math.sqrt(1 - zeta**2))
    assert cd.damping_ratio(cmath.exp(s * DT), DT) == pytest.approx(zeta, rel=1e-12)


def test_cli_json_shape(capsys):
    assert main(["experiment", "controller-design", "--json"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    data = json.loads(out[-1])
    assert set(data["loops"]) == {"forward", "rotation_p2p", "orientation_inner", "crosstrack_outer"}
    for loop in data["loops"].values():
        assert all(len(p) == 2 and all(isinstance(c, float) for c in p) for p in loop["closed_loop_poles"])
        assert isinstance(loop["phase_margin_deg"], float)
        assert isinstance(loop["bandwidth_rad_s"], float)
        assert isinstance(loop["thesis"], dict) and "phase_margin_deg" in loop["thesis"]


def test_cli_table_without_json(capsys):
    assert main(["experiment", "controller-design"]) == 0
    out = capsys.readouterr().out
    assert "forward" in out and "crosstrack_outer" in out and not out.strip().startswith("{")
