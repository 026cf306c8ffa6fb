"""The z-domain loop design of thesis section 3.6 (run by `follow experiment controller-design`).

The linearised platform + PTU model (eq. 3.6.4, about tx = 0, tz = 1 m, theta = 0,
v = 0.75 m/s, omega = 0) in continuous time is::

    d tx/dt = -0.75 theta      d tz/dt = -v      d theta/dt = omega
    phi = tx / tz = tx         alpha = theta - phi

It is sampled at 12 Hz (eq. 3.6.5) with python-control's ``c2d``. Eq. 3.6.5 as printed
is exactly the *backward-difference* discretisation (every integrator becomes
``dt z / (z - 1)``, hence the plant zeros at z = 0 the text mentions); a zero-order
hold gives ``dt / (z - 1)`` (one sample more delay) and is reported as a variant.

All four loops are unity negative feedback ``u = -C y`` with the gains of tables 3.2/3.3:

* ``forward`` (eq. 3.6.7, figure 3.24): C = K1 + tau_i dt / (z - 1) on G_v = tz/v.
  This parallel form is the one figure 3.24 draws (the integrator block ``K Ts/(z-1)``
  with K = tau_i beside the gain K1); it puts the PI zero at z = 1 - tau_i dt / K1 =
  0.9958 as the text says. Eq. 3.6.7 as printed, K1 (tz + tau_i sum tz), puts the zero
  at 1.075 (1.006 with dt) and the loop is unstable; both are reported as variants.
* ``rotation_p2p`` (eq. 3.6.9, figure 3.26): C = K2 on G_w1 = alpha/omega (eq. 3.6.10).
* ``orientation_inner`` (eq. 3.6.11, figure 3.29): C = K3 on theta/omega (phi + alpha =
  theta in the linear model, eq. 3.6.12).
* ``crosstrack_outer``: figure 3.29 is a cascade ("given the controlled inner loop"),
  L = K4 * (tx/theta) * T_inner with T_inner = K3 G / (1 + K3 G); as a law that is
  omega = K3 (phi + alpha + K4 tx). The law read as K3 (phi + alpha) + K4 tx is reported
  as the ``parallel_law`` variant.

Bandwidth is computed here (:func:`closed_loop_bandwidth`) because python-control
0.10.2's ``bandwidth()`` is wrong for discrete-time systems. docs/control-design.md
has the derivation and the comparison with the thesis's figures.
"""
from __future__ import annotations

import cmath
import math
import warnings
from typing import Callable

import control as ct
import numpy as np
from scipy.optimize import brentq

from services.controller.laws import (
    DESIGN_DT_S,
    LINEARISATION_POINT,
    THESIS_DESIGN_FIGURES,
    THESIS_K1 as K1,
    THESIS_K2 as K2,
    THESIS_K3 as K3,
    THESIS_K4 as K4,
    THESIS_TAU_I as TAU_I,
)

SAMPLE_TIME_S = DESIGN_DT_S  # eq. 3.6.5: "a sampling frequency of 12 fps"
LINEARISATION_SPEED_M_S = LINEARISATION_POINT["v_m_s"]  # eq. 3.6.4 (tz = 1 m, so phi = tx)
DISCRETISATIONS = ("backward_diff", "zoh")  # eq. 3.6.5 as printed, and the exact sampled plant

# Output / input order of the plant (eq. 3.6.6).
OUTPUTS = ("tx", "tz", "theta", "phi", "alpha")
INPUTS = ("v", "omega")


def linearised_plant() -> ct.StateSpace:
    """Continuous-time linearisation of eq. 3.6.3 about the operating point of eq. 3.6.4.

    States (tx, tz, theta), inputs (v, omega), outputs (tx, tz, theta, phi, alpha)::

        x' = A x + B u,  A = [[0, 0, -v0], [0, 0, 0], [0, 0, 0]],  B = [[0, 0], [-1, 0], [0, 1]]
        phi = tx / tz0 = tx (tz0 = 1 m),  alpha = theta - phi
    """
    v0 = LINEARISATION_SPEED_M_S
    A = np.array([[0.0, 0.0, -v0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    B = np.array([[0.0, 0.0], [-1.0, 0.0], [0.0, 1.0]])
    C = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0], [1.0, 0, 0], [-1.0, 0, 1.0]])
    return ct.ss(A, B, C, np.zeros((5, 2)), inputs=list(INPUTS), outputs=list(OUTPUTS))


def discrete_plant(method: str = "backward_diff", dt: float = SAMPLE_TIME_S) -> dict[tuple[str, str], ct.TransferFunction]:
    """The sampled plant G(z) of eq. 3.6.5 as SISO transfer functions keyed (output, input).

    ``method="backward_diff"`` reproduces eq. 3.6.5 exactly (e.g. tz/v = -dt z/(z-1),
    alpha/omega = dt z/(z-1) + 0.75 dt^2 z^2/(z-1)^2 = 0.0885 z (z - 0.9412)/(z-1)^2,
    eq. 3.6.10); ``method="zoh"`` is the zero-order-hold sampling (tz/v = -dt/(z-1)).
    """
    if method not in DISCRETISATIONS:
        raise ValueError(f"unknown discretisation {method!r}; one of {DISCRETISATIONS}")
    continuous = ct.tf(linearised_plant())
    # Sampling each SISO channel (rather than the state-space model, whose repeated pole at
    # s = 0 comes back from ss->tf as 1 +- 1e-3) keeps the double integrators exact.
    return {
        (out, inp): _sampled(_cleaned(ct.minreal(continuous[i, j], verbose=False)), dt, method)
        for i, out in enumerate(OUTPUTS)
        for j, inp in enumerate(INPUTS)
    }


def _sampled(G: ct.TransferFunction, dt: float, method: str) -> ct.TransferFunction:
    if not np.any(np.squeeze(ct.tfdata(G)[0])):  # a channel with no coupling (e.g. tz/omega)
        return ct.tf([0.0], [1.0], dt)
    return ct.c2d(G, dt, method=method)


def _cleaned(G: ct.TransferFunction, tol: float = 1e-12) -> ct.TransferFunction:
    """G with round-off coefficients (|c| < tol * max|c|) set to zero."""
    num, den = (np.atleast_1d(np.squeeze(a)).astype(float) for a in ct.tfdata(G))
    num[np.abs(num) < tol * np.max(np.abs(num), initial=0.0)] = 0.0
    den[np.abs(den) < tol * np.max(np.abs(den))] = 0.0
    num = np.trim_zeros(num, "f") if np.any(num) else np.array([0.0])
    return ct.tf(num, den, G.dt)


def _z(dt: float) -> ct.TransferFunction:
    return ct.tf([1.0, 0.0], [1.0], dt)


# --- open loops (negative feedback u = -C y); each returns L(z) = C(z) G(z) ----------------

def forward_open_loop(G, dt: float = SAMPLE_TIME_S, form: str = "figure") -> ct.TransferFunction:
    """Eq. 3.6.7 on G_v = tz/v (eq. 3.6.8).

    ``form="figure"`` (figure 3.24): C = K1 + tau_i dt/(z-1), i.e.
    v(k) = K1 tz(k) + tau_i dt sum_{m<k} tz(m); zero at 1 - tau_i dt/K1 = 0.9958.
    ``form="printed"``: C = K1 (1 + tau_i/(z-1)), eq. 3.6.7 read literally.
    ``form="printed_dt"``: C = K1 (1 + tau_i dt/(z-1)).
    """
    z = _z(dt)
    controllers = {
        "figure": K1 + TAU_I * dt / (z - 1),
        "printed": K1 * (1 + TAU_I / (z - 1)),
        "printed_dt": K1 * (1 + TAU_I * dt / (z - 1)),
    }
    return ct.minreal(controllers[form] * G[("tz", "v")], verbose=False)


def rotation_open_loop(G, dt: float = SAMPLE_TIME_S) -> ct.TransferFunction:
    """Eq. 3.6.9 on G_w1 = alpha/omega (eq. 3.6.10): L = K2 G_w1."""
    return ct.minreal(K2 * G[("alpha", "omega")], verbose=False)


def inner_open_loop(G, dt: float = SAMPLE_TIME_S) -> ct.TransferFunction:
    """Orientation regulation (figure 3.29 inner loop): L = K3 theta/omega."""
    return ct.minreal(K3 * G[("theta", "omega")], verbose=False)


def outer_open_loop(G, dt: float = SAMPLE_TIME_S, form: str = "cascade") -> ct.TransferFunction:
    """Cross-track regulation (figure 3.29 outer loop, "given the controlled inner loop").

    ``form="cascade"``: L = K4 (tx/theta) K3 G_th / (1 + K3 G_th), with G_th = theta/omega
    and tx/theta = -0.75 G_th (one more integrator, eq. 3.6.12); the law
    omega = K3 (phi + alpha + K4 tx).
    ``form="parallel_law"``: omega = K3 (phi + alpha) + K4 tx, broken at the tx feedback:
    L = K4 (tx/omega) / (1 + K3 theta/omega).
    """
    G_theta = G[("theta", "omega")]
    if form == "cascade":
        tx_per_theta = -LINEARISATION_SPEED_M_S * G_theta
        inner_closed = ct.feedback(K3 * G_theta, 1)
        loop = K4 * tx_per_theta * inner_closed
    else:
        loop = K4 * G[("tx", "omega")] * ct.feedback(1, K3 * G_theta)
    return ct.minreal(loop, tol=1e-6, verbose=False)


LOOPS: dict[str, Callable] = {
    "forward": forward_open_loop,
    "rotation_p2p": rotation_open_loop,
    "orientation_inner": inner_open_loop,
    "crosstrack_outer": outer_open_loop,
}


# --- analysis ------------------------------------------------------------------------------

def closed_loop_bandwidth(T: ct.TransferFunction, dbdrop: float = -3.0, points: int = 4000) -> float:
    """The -3 dB bandwidth (rad/s) of a discrete-time SISO system, from its frequency response.

    The first frequency w in (0, pi/dt] at which |T(e^{j w dt})| falls ``dbdrop`` dB below
    the DC gain |T(1)|, found on a log grid and refined with Brent's method. NaN when the
    response never drops that far before Nyquist. Written here because
    ``control.bandwidth`` 0.10.2 mishandles discrete-time systems.
    """
    dt = T.dt
    if not dt or dt is True:
        raise ValueError("closed_loop_bandwidth needs a discrete-time system with a numeric dt")
    nyquist = math.pi / dt
    target = abs(complex(T(1.0))) * 10.0 ** (dbdrop / 20.0)

    def excess(w: float) -> float:
        return abs(complex(T(cmath.exp(1j * w * dt)))) - target

    grid = np.geomspace(nyquist * 1e-5, nyquist, points)
    mags = np.abs(np.asarray(T(np.exp(1j * grid * dt)), dtype=complex).ravel())
    below = np.nonzero(mags < target)[0]
    if below.size == 0:
        return math.nan
    i = int(below[0])
    if i == 0:
        return float(grid[0])
    return float(brentq(excess, grid[i - 1], grid[i], xtol=1e-12))


def damping_ratio(pole: complex, dt: float) -> float:
    """zeta of the s-plane equivalent s = ln(z)/dt of a z-plane pole (1 for real poles in (0,1))."""
    s = cmath.log(complex(pole)) / dt
    return float(-s.real / abs(s)) if abs(s) > 0 else math.nan


def _sorted_points(values) -> list[list[float]]:
    points = sorted((complex(v) for v in np.atleast_1d(values)), key=lambda c: (round(c.real, 9), c.imag))
    return [[float(c.real), float(c.imag)] for c in points]


def analyse_loop(L: ct.TransferFunction) -> dict:
    """Closed-loop poles/zeros, margins, bandwidth and damping of the unity feedback of L."""
    T = ct.feedback(L, 1)
    poles = np.atleast_1d(ct.poles(T))
    with warnings.catch_warnings():  # margin evaluates L at its poles on the unit circle
        warnings.simplefilter("ignore", RuntimeWarning)
        _, phase_margin, _, crossover = ct.margin(L)
    return {
        "closed_loop_poles": _sorted_points(poles),
        "closed_loop_zeros": _sorted_points(ct.zeros(T)),
        "stable": bool(np.all(np.abs(poles) < 1.0)),
        "phase_margin_deg": float(phase_margin),
        "crossover_rad_s": float(crossover),
        "bandwidth_rad_s": closed_loop_bandwidth(T),
        "damping": min(damping_ratio(p, L.dt) for p in poles),
        "open_loop": _tf_text(L),
    }


def _tf_text(L: ct.TransferFunction) -> str:
    num, den = (np.atleast_1d(np.squeeze(a)) for a in ct.tfdata(L))
    fmt = lambda c: "[" + ", ".join(f"{x:.6g}" for x in c) + "]"  # noqa: E731
    return f"num {fmt(num)} / den {fmt(den)} in z, dt={L.dt:.6g} s"


def compare_with_thesis(computed: dict, thesis: dict) -> dict:
    """Computed minus thesis (phase margin, damping), computed / thesis (bandwidth), and the
    largest distance from a printed thesis pole to the nearest computed pole."""
    out = {}
    if "phase_margin_deg" in thesis:
        out["phase_margin_diff_deg"] = computed["phase_margin_deg"] - thesis["phase_margin_deg"]
    if "bandwidth_rad_s" in thesis:
        out["bandwidth_ratio"] = computed["bandwidth_rad_s"] / thesis["bandwidth_rad_s"]
    if "damping" in thesis:
        out["damping_diff"] = computed["damping"] - thesis["damping"]
    if "closed_loop_poles" in thesis:
        ours = [complex(re, im) for re, im in computed["closed_loop_poles"]]
        out["pole_distance"] = max(min(abs(complex(re, im) - p) for p in ours) for re, im in thesis["closed_loop_poles"])
    return out


def inner_loop_reconstruction(dt: float = SAMPLE_TIME_S) -> ct.TransferFunction:
    """The open loop whose figures the thesis prints for the inner loop: L = K3 dt^2/(z-1).

    (pole 1 - K3 dt^2 = 0.9792, crossover 0.25 rad/s, PM 89.4 deg): the sample time applied
    twice on a zero-order-hold integrator. See docs/control-design.md.
    """
    return K3 * dt * dt / (_z(dt) - 1)


def design_report(dt: float = SAMPLE_TIME_S) -> dict:
    """Everything the command prints: each loop under eq. 3.6.5, its ZOH variant, the thesis figures."""
    plants = {method: discrete_plant(method, dt) for method in DISCRETISATIONS}
    loops = {}
    for name, build in LOOPS.items():
        entry = analyse_loop(build(plants["backward_diff"], dt))
        zoh = analyse_loop(build(plants["zoh"], dt))
        entry["zoh"] = {k: zoh[k] for k in ("closed_loop_poles", "stable", "phase_margin_deg", "bandwidth_rad_s", "damping")}
        entry["thesis"] = THESIS_DESIGN_FIGURES[name]
        entry["vs_thesis"] = compare_with_thesis(entry, entry["thesis"])
        loops[name] = entry
    variants = {
        "forward_printed": forward_open_loop(plants["backward_diff"], dt, form="printed"),
        "forward_printed_dt": forward_open_loop(plants["backward_diff"], dt, form="printed_dt"),
        "crosstrack_parallel_law": outer_open_loop(plants["backward_diff"], dt, form="parallel_law"),
        "orientation_inner_dt_twice": inner_loop_reconstruction(dt),
    }
    return {
        "sample_time_s": dt,
        "discretisation": "backward_diff (eq. 3.6.5 as printed); zoh as variant",
        "operating_point": LINEARISATION_POINT,
        "gains": {"K1": K1, "tau_i": TAU_I, "K2": K2, "K3": K3, "K4": K4},
        "loops": loops,
        "variants": {name: analyse_loop(L) for name, L in variants.items()},
    }


def _fmt_poles(points: list[list[float]]) -> str:
    return ", ".join(f"{re:.4f}{im:+.4f}i" if abs(im) > 1e-9 else f"{re:.4f}" for re, im in points)


def format_table(report: dict) -> str:
    rows = [f"{'loop':<30}{'poles (z)':<34}{'PM deg':>8}{'BW rad/s':>10}{'zeta':>7}  thesis"]
    for name, entry in {**report["loops"], **{f"[{k}]": v for k, v in report["variants"].items()}}.items():
        thesis = entry.get("thesis")
        thesis_text = ", ".join(f"{k}={v}" for k, v in thesis.items()) if thesis else ""
        rows.append(
            f"{name:<30}{_fmt_poles(entry['closed_loop_poles']):<34}{entry['phase_margin_deg']:>8.2f}"
            f"{entry['bandwidth_rad_s']:>10.3f}{entry['damping']:>7.3f}  {thesis_text}"
        )
        if "zoh" in entry:
            zoh = entry["zoh"]
            rows.append(f"{'  zoh':<30}{_fmt_poles(zoh['closed_loop_poles']):<34}{zoh['phase_margin_deg']:>8.2f}"
                        f"{zoh['bandwidth_rad_s']:>10.3f}{zoh['damping']:>7.3f}")
    return "\n".join(rows)
