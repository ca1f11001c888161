"""Campaign benchmark: ``campaign/lqr-robustness``.

The shipped 200-run LQR campaign (``examples/campaigns/lqr-robustness.toml``: benchmark task A
on perturbed Crazyflies, dt = 0.05 s, 60 steps) flown into a temporary folder with one worker
(in this process) and with a process pool of every core. ``runs_per_s`` counts runs per second
of wall time of :func:`quadx.campaign.run_campaign` (pool start-up and result writing included;
the imports are warmed up first, as in a second campaign of a session).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from quadx.bench._registry import register
from quadx.campaign import load_spec, run_campaign, spec_from_dict

SPEC = Path(__file__).resolve().parents[2] / "examples" / "campaigns" / "lqr-robustness.toml"


def _spec(quick: bool):
    spec = load_spec(SPEC)
    if not quick:
        return spec
    data = {**spec.data, "campaign": {**spec.data["campaign"], "samples": 40}}
    return spec_from_dict(data)


@register("campaign/lqr-robustness")
def bench_lqr_campaign(quick: bool = False) -> dict:
    """Runs per second of the 200-run LQR campaign with 1 worker and with all cores."""
    if not SPEC.is_file():
        return {"skipped": f"{SPEC} not found (the example specs ship with the source tree)"}
    spec = _spec(quick)
    cores = os.cpu_count() or 1
    figures: dict = {"runs": spec.n_runs}
    with tempfile.TemporaryDirectory(prefix="quadx-bench-campaign-") as tmp:
        run_campaign(spec, Path(tmp) / "warm-up", workers=1, progress=False)
        for workers in sorted({1, 2, cores}):
            res = run_campaign(spec, Path(tmp) / f"w{workers}", workers=workers, progress=False)
            figures[f"runs_per_s_{workers}_workers"] = res.runs_per_s
            figures[f"wall_s_{workers}_workers"] = res.wall_s
    return figures
