"""Figures of a rotor calibration, after the seed's Figs. 2.6-2.9: each shows the bench readings with
the fit (and, for thrust, eq. 2.38) above, and the residuals (reading - fit) below."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from ..calibration.rotor import RotorCalibration


def _fit_figure(title: str, xlabel: str, ylabel: str, unit: str, x, y, curves, residual):
    """Readings (x, y), fitted curves [(xs, ys, label, style)], residuals (x, r) in a lower panel."""
    fig, (top, low) = plt.subplots(2, 1, figsize=(7, 6), sharex=True, height_ratios=(3, 1.2),
                                   constrained_layout=True)
    top.plot(x, y, ".", ms=4, color="0.3", label="bench readings")
    for xs, ys, label, style in curves:
        top.plot(xs, ys, style, lw=1.5, label=label)
    top.set_ylabel(ylabel)
    top.set_title(title)
    top.legend(fontsize=8, loc="upper left")
    rx, r = residual
    low.axhline(0.0, color="k", lw=0.8)
    low.plot(rx, r, ".", ms=4, color="tab:red")
    low.set_ylabel(f"residual ({unit})")
    low.set_xlabel(xlabel)
    for ax in (top, low):
        ax.grid(alpha=0.3)
    return fig


def plot_thrust_rpm(cal: RotorCalibration):
    """Fig. 2.6: static thrust (N) against rpm, the fit T = c w^2 and eq. 2.38 for the propeller."""
    b = cal.bench
    rs = np.linspace(0.0, b.rpm.max(), 200)
    c = cal.thrust["c"]
    v = cal.vehicle
    curves = [(rs, cal.thrust_from_rpm(rs), f"fit c = {c.value:.4g} N/(rad/s)$^2$ ± {c.ci[1] - c.value:.2g}", "-"),
              (rs, cal.eq238_thrust_N(rs), f"eq. 2.38, {v.propeller_diameter_in:g}x{v.propeller_pitch_in:g} in "
                                           f"(c = {cal.c_eq238:.4g})", "--")]
    return _fit_figure(f"thrust against rpm ({b.n_rows} readings)", "rotor speed (rpm)", "thrust (N)", "N",
                       b.rpm, b.thrust_N, curves, (b.rpm, cal.thrust.residuals))


def plot_rpm_pwm(cal: RotorCalibration):
    """Fig. 2.7: rpm against pwm (us) with the fitted map; the dead band is shaded."""
    b, m = cal.bench, cal.rpm_map
    ps = np.linspace(b.pwm_us.min(), b.pwm_us.max(), 300)
    turning = b.rpm > 0
    fig = _fit_figure(f"rpm against pwm: {m.kind} map above a dead band", "pwm (us)", "rotor speed (rpm)", "rpm",
                      b.pwm_us, b.rpm, [(ps, m.rpm(ps), f"{m.kind} fit", "-")],
                      (b.pwm_us[turning], m.fit.residuals))
    if m.dead_band_edge_us is not None:
        for ax in fig.axes:
            ax.axvspan(b.pwm_us.min(), m.dead_band_edge_us, color="orange", alpha=0.15,
                       label=f"dead band (< {m.dead_band_edge_us:.0f} us)" if ax is fig.axes[0] else None)
        fig.axes[0].legend(fontsize=8, loc="upper left")
    return fig


def _against_pwm(cal: RotorCalibration, column: str, label: str, unit: str, of_rpm):
    b = cal.bench
    ps = np.linspace(b.pwm_us.min(), b.pwm_us.max(), 300)
    y = b.column(column)
    fitted = of_rpm(cal.rpm_map.rpm(b.pwm_us))
    return _fit_figure(f"{label} against pwm: the rpm map composed with the {label} fit", "pwm (us)",
                       f"{label} ({unit})", unit, b.pwm_us, y,
                       [(ps, of_rpm(cal.rpm_map.rpm(ps)), "composed fit", "-")], (b.pwm_us, y - fitted))


def plot_thrust_pwm(cal: RotorCalibration):
    """Fig. 2.8: thrust (N) against pwm (us), composed from the rpm map and T = c w^2."""
    return _against_pwm(cal, "thrust_N", "thrust", "N", cal.thrust_from_rpm)


def plot_torque_pwm(cal: RotorCalibration):
    """Fig. 2.9: rotor torque (N·m) against pwm (us), composed from the rpm map and Q = a w^2."""
    return _against_pwm(cal, "torque_N_m", "torque", "N·m", cal.torque_from_rpm)


def calibration_figures(cal: RotorCalibration) -> dict:
    """The figures the bench columns allow: name -> matplotlib Figure (fig2_6_thrust_rpm, ...)."""
    b = cal.bench
    figs = {}
    if cal.thrust is not None:
        figs["fig2_6_thrust_rpm"] = plot_thrust_rpm(cal)
    if cal.rpm_map is not None:
        figs["fig2_7_rpm_pwm"] = plot_rpm_pwm(cal)
        if cal.thrust is not None and b.thrust_N is not None:
            figs["fig2_8_thrust_pwm"] = plot_thrust_pwm(cal)
        if b.torque_N_m is not None:
            figs["fig2_9_torque_pwm"] = plot_torque_pwm(cal)
    return figs
