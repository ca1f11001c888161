"""``quadx demo``: the main job writes its figures, animation and summary, and flies well."""

from __future__ import annotations

import json

from PIL import Image

from quadx.cli import main


def test_demo_writes_figures_and_summary(tmp_path, capsys):
    out = tmp_path / "quadx-demo"
    assert main(["demo", "--out", str(out), "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    summary = json.loads((out / "summary.json").read_text())
    assert printed["runs"] == summary["runs"]
    for name in ("path_3d.png", "nmpc_states.png", "lqr_states.png", "solve_times.png", "figure8.gif"):
        assert (out / name).stat().st_size > 1000, name
    gif = Image.open(out / "figure8.gif")
    assert gif.n_frames > 10
    lqr, nmpc = summary["runs"]["lqr-hover"], summary["runs"]["nmpc-figure8"]
    assert lqr["converged"] and lqr["final_position_error_m"] < 0.01 and lqr["saturation_fraction"] < 0.5
    assert nmpc["rmse_m"] < 0.1 and nmpc["fallbacks"] == 0 and not nmpc["diverged"]
    assert nmpc["solve_ms"]["median"] > 0
    for name in ("rti-figure8", "linear-mpc-figure8"):
        run = summary["runs"][name]
        assert run["rmse_m"] < 0.12 and run["fallbacks"] == 0 and not run["diverged"], name
