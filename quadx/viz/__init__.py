"""Figures (matplotlib, Agg canvas; nothing here computes what it plots).

Contract: each function takes result objects from :mod:`quadx.sim`, :mod:`quadx.linearize`
(and later :mod:`quadx.mpc`) and returns a :class:`matplotlib.figure.Figure` with labelled axes
and units; :func:`save_figure` writes it.
"""

from quadx.viz._closed_loop import (
    new_figure,
    pole_map_figure,
    roa_figure,
    save_figure,
    step_response_figure,
    trajectory_figure,
)

__all__ = [
    "new_figure",
    "pole_map_figure",
    "roa_figure",
    "save_figure",
    "step_response_figure",
    "trajectory_figure",
]
