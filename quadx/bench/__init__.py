"""The project's benchmarks, run by ``quadx bench`` (and ``benchmarks/run.py``).

Contract: each benchmark is registered under a stable name (``sim/rk4-rollout``, ...)
and returns a dict of its figures; peers measured side by side in the same process go under
``baselines`` so ratios, not absolute times, carry the conclusion.
"""

from quadx.bench._registry import BENCHMARKS, benchmark_names, machine_info, register, run_benchmarks

__all__ = ["BENCHMARKS", "benchmark_names", "machine_info", "register", "run_benchmarks"]
