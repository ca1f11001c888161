"""C-export benchmarks: ``codegen/rk4-step``, ``codegen/lqr-step``, ``codegen/mpc-step``.

The export (:func:`quadx.codegen.generate`, Crazyflie, dt = 0.05 s) is built once per run in a
temporary folder with the Makefile's flags (:data:`quadx.codegen.BUILD_FLAGS`, -O2), and its
``quadx_bench`` program times the generated code in C: the best mean over 7 batches of calls for
the RK4 step and the LQR law, and each NMPC step of benchmark task B's closed loop (figure-eight,
N = 20, 200 steps; the first, cold step is reported apart). Beside each, the same work driven
from Python in the same process: the symbolic Function in CasADi's virtual machine, and the
compiled library called through ``casadi.external``.
"""

from __future__ import annotations

import json
import subprocess
import tempfile
from functools import lru_cache
from pathlib import Path

import numpy as np

from quadx.bench._registry import best_time, register
from quadx.codegen import BUILD_FLAGS, CodegenNMPC, build, generate
from quadx.mpc import figure8_reference
from quadx.params import QuadParams
from quadx.sim import run_closed_loop

DT = 0.05


class _Built:
    """A generated and built export in a temporary folder, kept for the benchmarks of one run."""

    def __init__(self) -> None:
        self._tmp = tempfile.TemporaryDirectory(prefix="quadx-bench-codegen-")
        self.params = QuadParams.preset("crazyflie")
        self.export = generate(Path(self._tmp.name), self.params, dt=DT, label="crazyflie")
        self.build = build(self.export, flags=BUILD_FLAGS)

    def run_c(self, calls: int, steps: int) -> dict:
        proc = subprocess.run(
            [str(self.build.executables["bench"]), str(calls), str(steps)], capture_output=True, text=True, check=True
        )
        return json.loads(proc.stdout)


@lru_cache(maxsize=2)
def _built() -> _Built:
    return _Built()


@lru_cache(maxsize=2)
def _c_figures(quick: bool) -> dict:
    return _built().run_c(20_000 if quick else 200_000, 40 if quick else 200)


def _state() -> tuple[np.ndarray, np.ndarray]:
    x = np.array([0.1, -0.2, 1.0, 0.3, -0.1, 0.05, 0.1, -0.05, 0.3, 0.2, -0.1, 0.05])
    omega_h = QuadParams.preset("crazyflie").omega_h
    return x, omega_h + np.array([3.0, -2.0, 1.0, 0.0])


@register("codegen/rk4-step")
def bench_rk4_step(quick: bool = False) -> dict:
    """Nanoseconds per call of the generated RK4 step, timed in C; Python-driven calls beside it."""
    import casadi as ca

    b = _built()
    c = _c_figures(quick)
    x, u = _state()
    rk4 = next(e for e in b.export.functions if e.key == "rk4_step")
    ext = ca.external(rk4.cg_name, str(b.build.libraries["model"]))
    return {
        "ns_per_call": c["rk4_ns_per_call"],
        "flags": " ".join(BUILD_FLAGS),
        "baselines": {
            "python_external_call_ns": best_time(lambda: ext(x, u), repeat=3) * 1e9,
            "python_casadi_vm_call_ns": best_time(lambda: rk4.function(x, u), repeat=3) * 1e9,
        },
    }


@register("codegen/lqr-step")
def bench_lqr_step(quick: bool = False) -> dict:
    """Microseconds per call of the generated LQR law, timed in C; the Python LQRController beside it."""
    b = _built()
    c = _c_figures(quick)
    x, _ = _state()
    ctrl = b.export.lqr
    x_ref = np.zeros(12)
    x_ref[2] = 1.0
    ctrl.reference = lambda t: x_ref
    return {
        "us_per_call": c["lqr_ns_per_call"] * 1e-3,
        "flags": " ".join(BUILD_FLAGS),
        "baselines": {"python_lqr_controller_us": best_time(lambda: ctrl(0.0, x), repeat=3) * 1e6},
    }


@register("codegen/mpc-step")
def bench_mpc_step(quick: bool = False) -> dict:
    """Per-step time of the generated NMPC (SQP + qrqp) on task B, in C and driven from Python."""
    import casadi as ca

    b = _built()
    c = _c_figures(quick)
    steps = 40 if quick else 200
    ref = figure8_reference()
    x0 = np.zeros(12)
    x0[2] = 1.0
    step = b.export.nmpc
    figures = {
        "us_per_call": c["nmpc_median_us"],
        "mean_us": c["nmpc_mean_us"],
        "max_us": c["nmpc_max_us"],
        "cold_us": c["nmpc_cold_us"],
        "failures": c["nmpc_failures"],
        "steps": steps,
        "solver": f"sqpmethod + qrqp, max_iter {step.max_iter}",
    }
    ext = ca.external(step.function.name(), str(b.build.libraries["nmpc"]))
    medians = {}
    for label, fun in (("python_driven_vm", step.function), ("python_driven_external", ext)):
        res = run_closed_loop(b.params, CodegenNMPC(step, ref, function=fun), x0, steps * DT, DT, reference=ref)
        solve_us = np.array([r.solve_s for r in res.records[1:]]) * 1e6
        medians[label] = float(np.median(solve_us))
        if label == "python_driven_vm":
            figures["rmse_m"] = float(res.metrics["rmse_m"])
    figures["baselines"] = {f"{k}_median_us": v for k, v in medians.items()}
    figures["ratio_c_to_python_driven"] = c["nmpc_median_us"] / medians["python_driven_vm"]
    return figures
