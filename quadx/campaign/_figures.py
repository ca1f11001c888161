"""Figures of a campaign report: distributions per sweep value (computing lives in ``_report``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from quadx.campaign._report import CampaignReport

__all__ = ["report_figures"]


def _per_group(report: CampaignReport, getter) -> list[np.ndarray]:
    out = []
    for g in report.groups:
        vals = []
        for r in report.records:
            if int(r["point"]) == g["point"] and r["status"] in ("ok", "diverged"):
                v = getter(r["metrics"])
                if v is not None and np.isfinite(v):
                    vals.append(float(v))
        out.append(np.asarray(vals))
    return out


def _ticks(ax, labels: list[str]) -> None:
    """One tick per sweep point; many or long labels stand upright in a small font."""
    ax.set_xticks(range(len(labels)))
    crowded = len(labels) > 12 or sum(len(s) for s in labels) > 80
    if crowded:
        ax.set_xticklabels(labels, rotation=90, fontsize=6)
    else:
        ax.set_xticklabels(labels, rotation=20 if len(labels) > 4 else 0)


def _boxes(ax, data: list[np.ndarray], labels: list[str]) -> None:
    pos = [i for i, d in enumerate(data) if d.size]
    if pos:
        ax.boxplot([data[i] for i in pos], positions=pos, widths=0.5, showfliers=True)
    _ticks(ax, labels)
    ax.grid(True, axis="y", alpha=0.3)


def report_figures(report: CampaignReport, directory: str | Path, *, fmt: str = "png") -> list[Path]:
    """Draw the report's figures into ``directory``.

    Returns the written paths.

    One figure ``summary.<fmt>`` with four panels per sweep value: success rate and converged
    fraction (%), position RMSE (m), max tilt (deg), controller step time (median and p90 per
    run, ms); and
    ``rmse_hist.<fmt>``, the RMSE histogram of each sweep value.

    Parameters
    ----------
    report : CampaignReport
        From :func:`quadx.campaign.summarize`.
    directory : str or pathlib.Path
        Output folder (created).
    fmt : str
        Image format (``"png"``, ``"pdf"``, ``"svg"``).
    """
    from matplotlib.ticker import NullFormatter, ScalarFormatter

    from quadx.viz import new_figure, save_figure

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    if len(report.sweep_axes) == 1:  # the axis name goes on the x label, the values on the ticks
        labels = [str(next(iter(g["sweep"].values()), g["label"])) for g in report.groups]
    else:
        labels = [g["label"] for g in report.groups]
    axis_name = ", ".join(a.rsplit(".", 1)[-1] for a in report.sweep_axes) or "campaign"
    tall = len(labels) > 12 or sum(len(s) for s in labels) > 80  # room for upright tick labels
    fig, axes = new_figure(2, 2, figsize=(11.0, 10.0 if tall else 7.5))
    ax = axes[0, 0]
    rates = [100 * (g["success_rate"] or 0.0) for g in report.groups]
    conv = [100 * (g["converged_fraction"] or 0.0) for g in report.groups]
    x = np.arange(len(labels))
    ax.bar(x - 0.2, rates, color="tab:green", width=0.4, label="flown to the end")
    ax.bar(x + 0.2, conv, color="tab:blue", width=0.4, label="converged")
    if len(labels) <= 12:
        for i, g in enumerate(report.groups):
            ax.text(i - 0.2, rates[i] + 1, f"{g['succeeded']}/{g['runs']}", ha="center", va="bottom", fontsize=8)
    _ticks(ax, labels)
    ax.set_ylim(0, 115)
    ax.set_ylabel("runs (%)")
    ax.set_xlabel(axis_name)
    ax.set_title("runs flown to the end and converged")
    ax.legend(loc="upper right", fontsize=8, framealpha=0.9)
    ax = axes[0, 1]
    _boxes(ax, _per_group(report, lambda m: m.get("rmse_m")), labels)
    ax.set_ylabel("position RMSE (m)")
    ax.set_xlabel(axis_name)
    ax.set_title("tracking error")
    ax = axes[1, 0]
    _boxes(ax, _per_group(report, lambda m: m.get("max_tilt_deg")), labels)
    ax.set_ylabel("max tilt (deg)")
    ax.set_xlabel(axis_name)
    ax.set_title("largest tilt per run")
    ax = axes[1, 1]
    med = _per_group(report, lambda m: (m.get("solve_ms") or {}).get("median"))
    p90 = _per_group(report, lambda m: (m.get("solve_ms") or {}).get("p90"))
    x = np.arange(len(labels))
    for data, dx, name, color in ((med, -0.15, "median", "tab:blue"), (p90, 0.15, "p90", "tab:orange")):
        pos = [i for i, d in enumerate(data) if d.size]
        if pos:
            parts = ax.boxplot([data[i] for i in pos], positions=x[pos] + dx, widths=0.25, patch_artist=True)
            for box in parts["boxes"]:
                box.set_facecolor(color)
                box.set_alpha(0.5)
            ax.plot([], [], color=color, lw=6, alpha=0.5, label=f"per-run {name}")
    fallbacks = [g["fallbacks"] for g in report.groups]
    if any(fallbacks):
        for i, n in enumerate(fallbacks):
            ax.annotate(f"{n} fallbacks", (i, 1.0), xycoords=("data", "axes fraction"), ha="center", va="top")
    _ticks(ax, labels)
    values = np.concatenate([d for d in med + p90 if d.size]) if any(d.size for d in med + p90) else np.ones(1)
    if values.min() > 0 and values.max() / values.min() > 30:  # log only when it spans decades
        ax.set_yscale("log")
        ax.yaxis.set_major_formatter(ScalarFormatter())
        ax.yaxis.set_minor_formatter(NullFormatter())
    else:
        ax.set_ylim(bottom=0)
    ax.set_ylabel("controller step time (ms)")
    ax.set_xlabel(axis_name)
    ax.set_title("solve time")
    ax.legend(loc="lower right", fontsize=8, framealpha=0.9)
    fig.suptitle(f"campaign {report.name}: {len(report.records)} runs")
    paths = [save_figure(fig, directory / f"summary.{fmt}", dpi=110)]

    fig, ax2 = new_figure(1, 1, figsize=(7.0, 4.5))
    ax = ax2[0, 0]
    rmse = _per_group(report, lambda m: m.get("rmse_m"))
    allv = np.concatenate([d for d in rmse if d.size]) if any(d.size for d in rmse) else np.zeros(1)
    bins = np.linspace(allv.min(), allv.max() if allv.max() > allv.min() else allv.min() + 1e-3, 30)
    for d, label in zip(rmse, labels, strict=True):
        if d.size:
            ax.hist(d, bins=bins, histtype="step", lw=1.5, label=label)
    ax.set_xlabel("position RMSE (m)")
    ax.set_ylabel("runs")
    ax.set_title(f"campaign {report.name}: RMSE distribution")
    if len(labels) > 1:
        ax.legend(title=axis_name)
    ax.grid(True, alpha=0.3)
    paths.append(save_figure(fig, directory / f"rmse_hist.{fmt}", dpi=110))
    return paths
