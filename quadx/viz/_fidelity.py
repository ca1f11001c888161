"""Figures of controllers on a plant with more physics than their model: motor lag, drag.

:func:`prediction_model_figure` draws controllers with different prediction models flown on one
plant (e.g. the NMPC predicting with the seed's model and with the full 16-state model on the full
Crazyflie: the ground track against the reference, and the tilt over time, where a vehicle that
flips over crosses 90 deg); :func:`model_comparison_figure` draws flights of several controllers on
the same plant (position error on a log scale, the rotor speeds of each); :func:`motor_lag_figure`
draws a linear check or a sweep against the motor time constant. They take results; nothing here
computes what it plots.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from quadx.viz._closed_loop import new_figure

__all__ = ["model_comparison_figure", "motor_lag_figure", "prediction_model_figure"]

#: Margin around the reference's ground track in which the tracks are drawn, m.
_TRACK_MARGIN_M = 0.75


def prediction_model_figure(
    results: Mapping[str, object], *, title: str = "prediction model: seed vs full, on the full plant"
) -> Figure:
    """Ground track (m) and tilt (deg) of each run, the flips marked.

    A run that ended flipped over (tilt past 90 deg: :func:`quadx.sim.vehicle_lost`) is marked at
    its last state with a cross; the ground track
    is drawn within a margin around the reference's (that of the longest run), so a run that flew
    away does not squash it.

    Parameters
    ----------
    results : mapping of str to ClosedLoopResult
        Runs by label (e.g. ``{"seed prediction": ..., "full prediction": ...}``); each needs
        ``t``, ``X`` and ``X_ref`` and ``metrics["rmse_m"]``.
    title : str
        Figure title.
    """
    from quadx.sim import tilt_deg

    fig, ax = new_figure(1, 2, figsize=(12.0, 5.0))
    track, tilt = ax[0, 0], ax[0, 1]
    longest = max(results.values(), key=lambda res: len(res.t), default=None)
    if longest is not None:  # the reference of the longest run (a run that flipped may have stopped)
        R = longest.X_ref
        track.plot(R[:, 0], R[:, 1], "k--", lw=1.2, label="reference")
        lo, hi = R[:, 0:2].min(axis=0) - _TRACK_MARGIN_M, R[:, 0:2].max(axis=0) + _TRACK_MARGIN_M
        track.set_xlim(lo[0], hi[0])
        track.set_ylim(lo[1], hi[1])
    for i, (label, res) in enumerate(results.items()):
        color = f"C{i}"
        angle = tilt_deg(res.X)
        flipped = bool(getattr(res, "diverged", False)) and "flipped over" in getattr(res, "message", "")
        # the runner ends a run at the last state before the vehicle is lost, one sample earlier
        flip = f", flips at {res.t[-1] + res.dt:.2f} s" if flipped else ""
        name = f"{label} (RMSE {res.metrics['rmse_m']:.3f} m{flip})"
        track.plot(res.X[:, 0], res.X[:, 1], color=color, lw=1.6, label=name)
        tilt.plot(res.t, angle, color=color, lw=1.6, label=name)
        if flipped:
            track.plot(res.X[-1, 0], res.X[-1, 1], "x", color=color, ms=10, mew=2, label=f"{label}: upside down")
            tilt.plot(res.t[-1], angle[-1], "x", color=color, ms=10, mew=2, label=f"{label}: upside down")
    tilt.axhline(90.0, color="k", ls=":", lw=1)
    track.set(xlabel="x [m]", ylabel="y [m]", title="ground track")
    track.set_aspect("equal", adjustable="box")
    tilt.set(xlabel="time t [s]", ylabel="tilt [deg]", title="tilt from level (dotted: upside down)")
    for a in (track, tilt):
        a.legend(loc="best", fontsize="small")
    fig.suptitle(title)
    return fig


_NX_SEED = 12


def model_comparison_figure(runs: Mapping[str, object], *, title: str | None = None) -> Figure:
    """Position error and rotor speeds of flights on one plant.

    Top: the position error ``|p - p_ref|`` (m, log scale) of every flight, ended with an ``x`` where
    a flight left the model's domain. Below, one panel per flight: the four rotor speeds (rad/s)
    the plant turns at, the actual ones (solid) when the plant has motor states, and the
    commands (thin, dashed), with the limits (dotted).

    Parameters
    ----------
    runs : mapping
        Label -> :class:`quadx.sim.ClosedLoopResult`.
    title : str, optional
        The figure's title.
    """
    if not runs:
        raise ValueError("runs must name at least one flight")
    n = len(runs)
    fig = Figure(figsize=(4.2 * max(n, 2), 7.0), layout="constrained")
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(2, n)
    top = fig.add_subplot(grid[0, :])
    floor = 1e-9
    for i, (label, res) in enumerate(runs.items()):
        err = np.maximum(np.asarray(res.position_error, dtype=float), floor)
        verdict = "diverged" if res.diverged else ("converged" if res.converged() else "not converged")
        (line,) = top.semilogy(res.t, err, color=f"C{i}", label=f"{label} ({verdict})")
        if res.diverged:
            top.semilogy(res.t[-1], err[-1], "x", color=line.get_color(), ms=9, mew=2)
        ax = fig.add_subplot(grid[1, i])
        actual = res.X.shape[1] > _NX_SEED
        if res.U.size:
            for j in range(res.U.shape[1]):
                color = f"C{j}"
                if actual:
                    ax.plot(res.t, res.X[:, _NX_SEED + j], color=color, lw=1.2, label=f"Omega_{j + 1}")
                    ax.step(res.t[:-1], res.U[:, j], where="post", color=color, lw=0.6, ls="--")
                else:
                    ax.step(res.t[:-1], res.U[:, j], where="post", color=color, lw=1.2, label=f"omega_{j + 1}")
        p = res.params
        for lim in (p.omega_min, p.omega_max):
            if np.isfinite(lim):
                ax.axhline(lim, color="k", ls=":", lw=1)
        what = "solid: actual, dashed: commanded" if actual else "commanded"
        ax.set(xlabel="time t [s]", ylabel="rotor speed [rad/s]")
        ax.set_title(f"{label}\n{what}", fontsize="medium")
        ax.legend(loc="best", fontsize="small")
    top.set(xlabel="time t [s]", ylabel="position error [m]", title="position error (x: left the model's domain)")
    top.legend(loc="best")
    if title:
        fig.suptitle(title)
    return fig


def motor_lag_figure(
    tau_m,
    series: Mapping[str, np.ndarray],
    *,
    ylabel: str = "closed-loop spectral radius [-]",
    bound: float | None = 1.0,
    log: bool = False,
    verdicts: Mapping[str, np.ndarray] | None = None,
    title: str | None = None,
) -> Figure:
    """A quantity against the motor time constant, per controller.

    Parameters
    ----------
    tau_m : array_like, shape (n,)
        Motor time constants, s (plotted in ms).
    series : mapping
        Label -> values at ``tau_m`` (n,): e.g. the spectral radius of each LQR's sampled loop,
        or each sweep point's final position error (m).
    ylabel : str
        The quantity and its unit.
    bound : float, optional
        A horizontal line: the stability bound (1 for a spectral radius); None: no line.
    log : bool
        Logarithmic y axis.
    verdicts : mapping, optional
        Label -> booleans at ``tau_m`` (n,): True (converged) drawn as a filled circle, False
        (not converged) as an ``x``, on that label's line.
    title : str, optional
        The figure's title.
    """
    tau_ms = 1e3 * np.asarray(tau_m, dtype=float).ravel()
    fig, axes = new_figure(figsize=(8.0, 4.8))
    ax = axes[0, 0]
    for i, (label, values) in enumerate(series.items()):
        y = np.asarray(values, dtype=float).ravel()
        if y.shape != tau_ms.shape:
            raise ValueError(f"series {label!r} has {y.size} values for {tau_ms.size} motor time constants")
        ax.plot(tau_ms, y, "-", color=f"C{i}", label=label)
        if verdicts is not None and label in verdicts:
            ok = np.asarray(verdicts[label], dtype=bool).ravel()
            ax.plot(tau_ms[ok], y[ok], "o", color=f"C{i}", ms=5)
            ax.plot(tau_ms[~ok], y[~ok], "x", color=f"C{i}", ms=8, mew=2)
    if bound is not None:
        ax.axhline(bound, color="k", ls=":", lw=1, label="stability bound")
    if log:
        ax.set_yscale("log")
    ax.set(xlabel="motor time constant tau_m [ms]", ylabel=ylabel)
    if verdicts is not None:
        ax.set_title("o: converged in flight, x: not converged (lost, or still off)", fontsize="small")
    ax.legend(loc="best")
    if title:
        fig.suptitle(title)
    return fig
