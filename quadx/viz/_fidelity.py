"""The figure of controllers with different prediction models flown on one plant.

E.g. the NMPC predicting with the seed's model and with the full (16-state) model, both on the
full Crazyflie plant: the ground track against the reference, and the tilt over time, where a
vehicle that flips over crosses 90 deg.
"""

from __future__ import annotations

from collections.abc import Mapping

from matplotlib.figure import Figure

from quadx.viz._closed_loop import new_figure

__all__ = ["prediction_model_figure"]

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
