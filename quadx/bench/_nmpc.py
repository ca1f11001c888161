"""NMPC benchmarks: ``nmpc-{ipopt,fatrop,sqp}/task-{a,b}``, ``nmpc-opti-baseline/task-b``.

The problems are :mod:`quadx.tasks`' (task A, point to point; task B, the figure-eight; the
same weights, horizon, plant and RMSE for both, as ``benchmarks/README.md`` describes them).
``nmpc-<solver>`` is the NMPC with :attr:`NMPCSettings.solver` = ``<solver>``: IPOPT (the
default), FATROP, the Gauss-Newton SQP with HPIPM.

``median_ms`` etc. are the wall times of the solver call (``StepRecord.solve_s``); the whole
controller call (reference sampling, warm-start shift, bookkeeping) is ``call_median_ms``.

The comparator of ``nmpc-ipopt/task-b``, run in the same process right after it
(``baselines``, and ``ratio_vs_tuned_nlpsol`` = our median / its median), is
:class:`TunedNlpsolNMPC`: the same NLP as an expert writes it for ``casadi.nlpsol`` and IPOPT
-- SX graph, the whole NLP and CasADi's derivatives of it generated as C and compiled
(``generate_dependencies``, ``-O1``, loaded by ``nlpsol`` from the library), primal and dual
warm start from the shifted solution with ``warm_start_init_point``, bound pushes of 1e-9 and
``mu_init`` 1e-6 (the fastest of 1e-2 .. 1e-8 on task B), output off -- but IPOPT's linear
algebra and scaling at their defaults and CasADi's derivatives of the whole NLP. Also there:
our NLP with CasADi's whole-NLP derivatives in its virtual machine. ``ipopt_floor`` replays
the run's warm problems, interleaved, with our IPOPT as run, capped at one Newton step and at
none, and with the comparator: the least a single-step warm start could cost, in the same ratio.
``nmpc-opti-baseline/task-b`` is a plain ``casadi.Opti`` script of the same problem (MX graph,
no ``expand``, primal warm start).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import os
import subprocess
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import casadi as ca
import numpy as np

from quadx.bench._registry import register, register_tasks
from quadx.compile_cache import cache_dir, find_compiler
from quadx.errors import CompileError
from quadx.model import build_model, fold_params, make_step
from quadx.mpc import NMPC, NMPCSettings, build_shooting_nlp, sample_reference
from quadx.mpc._nmpc import _WARM_IPOPT
from quadx.params import QuadParams
from quadx.sim import StepRecord, run_closed_loop
from quadx.tasks import TASK_B, TASKS

T = TypeVar("T")


def _task(name: str, quick: bool):
    """(params, reference, x0, steps) of task ``name``."""
    task = TASKS[name]
    return task.params(), task.reference(), task.x0(), task.n_steps(quick)


def _timed(make: Callable[[], T]) -> tuple[T, float]:
    """``make()`` and its wall time, s (a controller and its build time)."""
    t0 = time.perf_counter()
    out = make()
    return out, time.perf_counter() - t0


def _figures(params: QuadParams, controller, reference, x0: np.ndarray, steps: int) -> dict:
    dt = TASK_B.dt
    res = run_closed_loop(params, controller, x0, steps * dt, dt, reference=reference)
    P_ref = sample_reference(reference, res.t[1:])[:, 0:3]
    rmse = float(np.sqrt(np.mean(np.sum((res.X[1:, 0:3] - P_ref) ** 2, axis=1))))
    recs: list[StepRecord] = res.records
    ms = np.array([r.solve_s for r in recs]) * 1e3
    figures = {
        "median_ms": float(np.median(ms)),
        "p90_ms": float(np.percentile(ms, 90)),
        "max_ms": float(ms.max()),
        "mean_iterations": float(np.mean([r.iterations for r in recs])),
        "rmse_m": rmse,
        "fallbacks": int(sum(r.fallback is not None for r in recs)),
        "failures": int(sum(not r.success for r in recs)),
        "steps": len(recs),
    }
    calls = [r.extra["call_s"] for r in recs if "call_s" in r.extra]
    if calls:
        figures["call_median_ms"] = float(np.median(calls) * 1e3)
    qp = [r.extra["qp_iterations"] for r in recs if "qp_iterations" in r.extra]
    if qp:
        figures["mean_qp_iterations"] = float(np.mean(qp))
        figures["line_search_steps"] = int(sum(r.extra["line_search_steps"] for r in recs))
    return figures


def _nmpc_task(name: str, quick: bool = False, *, solver: str = "ipopt") -> dict:
    params, reference, x0, steps = _task(name, quick)
    settings = dataclasses.replace(TASKS[name].nmpc_settings(), solver=solver)
    mpc, build_s = _timed(lambda: _RecordingNMPC(params, reference, settings=settings, fallback="lqr"))
    figures = _figures(params, mpc, reference, x0, steps)
    figures.update(build_s=build_s, compiled=mpc.compiled)
    if name == "b" and solver == "ipopt":
        tuned, tuned_build_s = _timed(lambda: TunedNlpsolNMPC(params, reference, settings=TASK_B.nmpc_settings()))
        expert = _figures(params, tuned, reference, x0, steps)
        plain = NMPC(params, reference, settings=NMPCSettings(**_plain_fields()))
        base = _figures(params, plain, reference, x0, steps)
        figures["ratio_vs_tuned_nlpsol"] = figures["median_ms"] / expert["median_ms"]
        figures["ipopt_floor"] = _ipopt_floor(params, reference, settings, mpc.problems, tuned, rounds=3)
        figures["baselines"] = {
            "tuned_nlpsol_median_ms": expert["median_ms"],
            "tuned_nlpsol_p90_ms": expert["p90_ms"],
            "tuned_nlpsol_mean_iterations": expert["mean_iterations"],
            "tuned_nlpsol_rmse_m": expert["rmse_m"],
            "tuned_nlpsol_fallbacks": expert["fallbacks"],
            "tuned_nlpsol_build_s": tuned_build_s,
            "nlpsol_sx_whole_nlp_derivatives_vm_median_ms": base["median_ms"],
            "nlpsol_sx_whole_nlp_derivatives_vm_mean_iterations": base["mean_iterations"],
        }
    return figures


class _RecordingNMPC(NMPC):
    """The NMPC, keeping every warm solve's problem for :func:`_ipopt_floor`.

    ``problems`` holds ``(w0, p, lam_x0, lam_g0)`` of each warm-started solve since the last reset.
    """

    def reset(self) -> None:
        """Forget the plan, the counters and the recorded problems."""
        super().reset()
        self.problems: list[tuple[np.ndarray, ...]] = []

    def _nlpsol_call(self, warm: bool, w0, p, lam_x0, lam_g0) -> tuple[tuple | None, dict]:
        if warm:
            self.problems.append(tuple(np.array(a, dtype=float) for a in (w0, p, lam_x0, lam_g0)))
        return super()._nlpsol_call(warm, w0, p, lam_x0, lam_g0)


def _ipopt_floor(params: QuadParams, reference, settings: NMPCSettings, problems, tuned: NMPC, *, rounds: int) -> dict:
    """What IPOPT costs at fewer iterations: the same warm problems replayed, interleaved.

    Each recorded warm solve of the closed loop is solved again by our warm IPOPT as it is, by
    the same IPOPT capped at one iteration and at none (``max_iter`` 1 and 0: one Newton step
    after IPOPT's per-solve set-up, and the set-up alone), and by the tuned comparator, one after
    the other for each problem (so load drifts hit all four alike), ``rounds`` times over.

    Returns
    -------
    dict
        ``problems``, ``rounds``; per solver ``*_median_ms`` (wall time of the solver call) and
        ``*_mean_iterations``; the ratios of the medians to the comparator's:
        ``ratio_vs_tuned_nlpsol`` (as run), ``one_iteration_ratio_vs_tuned_nlpsol`` (what a warm
        start that needs a single Newton step could reach at best) and
        ``no_iteration_ratio_vs_tuned_nlpsol`` (IPOPT's set-up alone).
    """

    def capped(max_iter: int) -> NMPC:
        options = {**settings.ipopt_options, "max_iter": max_iter}
        return NMPC(params, reference, settings=dataclasses.replace(settings, ipopt_options=options), fallback=None)

    solvers = {"replay": NMPC(params, reference, settings=settings, fallback=None), "one_iteration": capped(1)}
    solvers.update(no_iteration=capped(0), tuned_nlpsol=tuned)
    times: dict[str, list[float]] = {name: [] for name in solvers}
    iterations: dict[str, list[int]] = {name: [] for name in solvers}
    for _ in range(rounds):
        for problem in problems:
            for name, solver in solvers.items():
                t0 = time.perf_counter()
                _, stats = solver._nlpsol_call(True, *problem)
                times[name].append(time.perf_counter() - t0)
                iterations[name].append(int(stats["iter_count"]))
    out: dict = {"problems": len(problems), "rounds": rounds}
    for name in solvers:
        out[f"{name}_median_ms"] = float(np.median(times[name]) * 1e3)
        out[f"{name}_mean_iterations"] = float(np.mean(iterations[name]))
    base = out["tuned_nlpsol_median_ms"]
    out["ratio_vs_tuned_nlpsol"] = out["replay_median_ms"] / base
    out["one_iteration_ratio_vs_tuned_nlpsol"] = out["one_iteration_median_ms"] / base
    out["no_iteration_ratio_vs_tuned_nlpsol"] = out["no_iteration_median_ms"] / base
    return out


def _plain_fields() -> dict:
    s = TASK_B.nmpc_settings()
    return {
        "N": s.N,
        "dt": s.dt,
        "Q": s.Q,
        "R": s.R,
        "Q_e": s.Q_e,
        "tol": s.tol,
        "block_derivatives": False,
        "compiled": False,
    }


# Per solver and task: the per-step solve time, iterations, RMSE, fallbacks.
register_tasks("nmpc-ipopt", _nmpc_task, TASKS)
register_tasks("nmpc-fatrop", functools.partial(_nmpc_task, solver="fatrop"), TASKS)
register_tasks("nmpc-sqp", functools.partial(_nmpc_task, solver="sqp"), TASKS)

#: IPOPT options of the tuned baseline: warm start as IPOPT's documentation describes it,
#: everything else at IPOPT's defaults (MUMPS with its scaling, gradient-based NLP scaling).
TUNED_IPOPT_WARM = {"print_level": 0, "sb": "yes", **_WARM_IPOPT, "mu_init": 1e-6}
#: Compiler flags of the baseline's generated NLP (5.8 MB of C; -O1 builds in about 20 s).
TUNED_FLAGS = ("-O1", "-march=native")


#: The Functions ``nlpsol`` with IPOPT evaluates, besides the NLP itself.
_NLP_FUNCTIONS = ("nlp_f", "nlp_g", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l", "nlp_grad")


def compiled_nlp_library(solver: ca.Function, *, flags: tuple[str, ...] = TUNED_FLAGS) -> Path:
    """The C of an ``nlpsol``'s NLP Functions, compiled and cached.

    What ``Function.generate_dependencies`` writes: the NLP and the derivative Functions the
    solver made (:data:`_NLP_FUNCTIONS`), in one source.

    Parameters
    ----------
    solver : casadi.Function
        An ``nlpsol`` Function.
    flags : tuple of str
        Compiler flags (``-fPIC -shared`` are added).

    Returns
    -------
    pathlib.Path
        The shared library, in the compile cache, keyed by the source, compiler and flags.

    Raises
    ------
    CompileError
        No C compiler, or it failed.
    """
    compiler = find_compiler()
    if compiler is None:
        raise CompileError("no C compiler found (set $CC or install gcc)")
    cg = ca.CodeGenerator("nlp.c", {"with_header": False})
    cg.add(solver.oracle())
    for name in _NLP_FUNCTIONS:
        cg.add(solver.get_function(name))
    source = cg.dump()
    key = hashlib.sha256("\0".join([source, *compiler, " ".join(flags), ca.__version__]).encode())
    root = cache_dir()
    root.mkdir(parents=True, exist_ok=True)
    lib = root / f"{solver.name()}-nlp-{key.hexdigest()[:20]}.so"
    if lib.is_file():
        return lib
    with tempfile.TemporaryDirectory(dir=root, prefix=".build-") as tmp:
        src = Path(tmp) / "nlp.c"
        src.write_text(source)
        out = Path(tmp) / "lib.so"
        cmd = [compiler[0], "-fPIC", "-shared", *flags, str(src), "-o", str(out), "-lm"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise CompileError(f"{' '.join(cmd)} failed:\n{proc.stderr[-4000:]}")
        os.replace(out, lib)
    return lib


class TunedNlpsolNMPC(NMPC):
    """Task B's NMPC as an expert writes it for ``nlpsol`` + IPOPT: the comparator of ``nmpc-ipopt``.

    The same NLP (SX, :func:`quadx.mpc.build_shooting_nlp`) without our per-interval derivative
    Functions: CasADi's derivatives of the whole NLP, generated as C with the NLP and compiled
    (:func:`compiled_nlp_library`), ``nlpsol`` loading them from the library. The same shifted
    primal-dual warm start as :class:`quadx.mpc.NMPC` (states, inputs, ``lam_x``, ``lam_g``),
    with :data:`TUNED_IPOPT_WARM`; cold solves at IPOPT's defaults. The solver is called as
    CasADi's documentation shows, with DM arguments (positional, the cheaper form), where the
    NMPC binds numpy buffers.

    Parameters
    ----------
    params : QuadParams
        The vehicle.
    reference : callable
        What to track.
    settings : NMPCSettings
        The problem and ``tol`` (its IPOPT speed options are not used).
    """

    def __init__(self, params: QuadParams, reference, *, settings: NMPCSettings) -> None:
        super().__init__(params, reference, settings=dataclasses.replace(settings, block_derivatives=False))

    def _build(self) -> None:
        settings = self.settings
        self.ocp = build_shooting_nlp(self.params, settings, self.Q_e)
        base = {"print_time": False, "error_on_fail": False}
        ipopt = {"tol": settings.tol, "max_iter": settings.max_iter}
        proto = ca.nlpsol("nmpc_tuned", "ipopt", self.ocp.nlp, {**base, "ipopt": ipopt})
        lib = str(compiled_nlp_library(proto))
        self._cold = ca.nlpsol(
            "nmpc_tuned_cold", "ipopt", lib, {**base, "ipopt": {**ipopt, "print_level": 0, "sb": "yes"}}
        )
        self.solver = ca.nlpsol("nmpc_tuned", "ipopt", lib, {**base, "ipopt": {**ipopt, **TUNED_IPOPT_WARM}})
        self._g_sign = None
        self._lbw, self._ubw = ca.DM(self.ocp.lbw), ca.DM(self.ocp.ubw)
        self._zero_g, self._zero_w = np.zeros(self.ocp.n_g), np.zeros(self.ocp.n_w)

    def _nlpsol_call(self, warm: bool, w0, p, lam_x0, lam_g0) -> tuple[tuple, dict]:
        # CasADi's cheaper standard call: positional, DM arguments (nlpsol_in order).
        solver = self.solver if warm else self._cold
        zero_g = ca.DM(self._zero_g)
        res = solver.call([ca.DM(w0), ca.DM(p), self._lbw, self._ubw, zero_g, zero_g, ca.DM(lam_x0), ca.DM(lam_g0)])
        return (res[0], res[3], res[4]), solver.stats()


class OptiNMPC:
    """The same NMPC as a typical ``casadi.Opti`` script (the baseline; a Controller).

    Parameters
    ----------
    params : QuadParams
        The vehicle.
    reference : callable
        What to track.
    settings : NMPCSettings
        The problem and ``tol`` (``settings.Q_e`` required).
    """

    def __init__(self, params: QuadParams, reference, settings: NMPCSettings) -> None:
        model = build_model(params)
        step = fold_params(make_step(model.f, settings.dt, "rk4", settings.substeps), model.p)
        N = settings.N
        opti = ca.Opti()
        X, U = opti.variable(12, N + 1), opti.variable(4, N)
        x0, ref = opti.parameter(12), opti.parameter(12, N + 1)
        w_h = params.omega_h
        J = 0
        for k in range(N):
            e = X[:, k] - ref[:, k]
            J += ca.bilin(settings.Q, e, e) + ca.bilin(settings.R, U[:, k] - w_h, U[:, k] - w_h)
            opti.subject_to(X[:, k + 1] == step(X[:, k], U[:, k]))
        e = X[:, N] - ref[:, N]
        opti.minimize(J + ca.bilin(settings.Q_e, e, e))
        opti.subject_to(X[:, 0] == x0)
        opti.subject_to(opti.bounded(params.omega_min, ca.vec(U), params.omega_max))
        opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "sb": "yes", "tol": settings.tol})
        self.opti, self.X, self.U, self.x0, self.ref = opti, X, U, x0, ref
        self.reference, self.settings, self.omega_h = reference, settings, w_h
        self.omega_min, self.omega_max = params.omega_min, params.omega_max
        self.reset()

    def reset(self) -> None:
        """Forget the previous solution."""
        self._guess = None
        self.last_step = StepRecord()

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        """Solve for state ``x`` (12,) at time ``t`` (s); rotor speeds (4,), rad/s."""
        t_call = time.perf_counter()
        N, opti = self.settings.N, self.opti
        opti.set_value(self.x0, x)
        opti.set_value(self.ref, sample_reference(self.reference, t + self.settings.dt * np.arange(N + 1)).T)
        if self._guess is None:
            opti.set_initial(self.X, np.tile(x[:, None], (1, N + 1)))
            opti.set_initial(self.U, self.omega_h)
        else:
            Xg, Ug = self._guess
            opti.set_initial(self.X, np.hstack([Xg[:, 1:], Xg[:, -1:]]))
            opti.set_initial(self.U, np.hstack([Ug[:, 1:], Ug[:, -1:]]))
        t0 = time.perf_counter()
        try:
            sol = opti.solve()
            ok, X, U = True, sol.value(self.X), np.atleast_2d(sol.value(self.U))
        except RuntimeError:
            ok, X, U = False, opti.debug.value(self.X), np.atleast_2d(opti.debug.value(self.U))
        solve_s = time.perf_counter() - t0
        stats = opti.stats()
        self._guess = (X, U)
        self.last_step = StepRecord(
            status=str(stats["return_status"]), success=ok, iterations=int(stats["iter_count"]), solve_s=solve_s
        )
        u = np.clip(U[:, 0], self.omega_min, self.omega_max)
        self.last_step.extra["call_s"] = time.perf_counter() - t_call  # the figures' call_median_ms
        return u


@register("nmpc-opti-baseline/task-b")
def bench_opti_task_b(quick: bool = False) -> dict:
    """Task B solved by a plain ``casadi.Opti`` script, for the ratio with ``nmpc-ipopt/task-b``."""
    params, reference, x0, steps = _task("b", quick)
    return _figures(params, OptiNMPC(params, reference, TASK_B.nmpc_settings()), reference, x0, steps)
