"""A reference along a sliding horizon: ``t + offsets`` for any ``t``, in one evaluation.

The MPCs sample their reference at ``t + j dt`` (j = 0..N) on every call. :func:`reference_window`
gives the object that does it for one reference and one set of offsets:

- a trajectory (:class:`quadx.reference.FigureEightReference` and its siblings) gets one CasADi
  Function of the scalar time, ``t -> (x_ref(t + o_j), a(t + o_j))`` for every offset, built
  once and evaluated through a ``Function.buffer()`` into arrays the window owns: one call of
  compiled code or of CasADi's virtual machine, no per-call arrays. The times ``t + o_j`` are
  formed inside with the same double additions as ``t + offsets`` in numpy, and the graph per
  time is the trajectory's own, so the values equal ``reference.evaluate(t + offsets)`` bit
  for bit (tested);
- any other :class:`quadx.reference.Reference` gets the generic window, which calls its
  ``evaluate`` (or ``sample`` when no acceleration is asked for) at ``t + offsets``.

A reference offers the fast form through an optional method ``window(offsets, compiled=)``;
the contract of :class:`quadx.reference.Reference` does not require it.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any, Literal

import casadi as ca
import numpy as np

from quadx.compile_cache import maybe_compile
from quadx.errors import ParameterError
from quadx.names import NX

__all__ = ["FunctionWindow", "GenericWindow", "ReferenceWindow", "reference_window", "window_function"]


class ReferenceWindow:
    """The base of the windows: the offsets.

    A window is called as ``window(t) -> (times, X, A)``; :meth:`hold` says that the caller
    keeps the arrays of the latest call (the next call then writes elsewhere).

    Parameters
    ----------
    offsets : array_like, shape (n,)
        Non-decreasing offsets from the window's time, s (an MPC's ``dt * arange(N + 1)``).

    Attributes
    ----------
    offsets : numpy.ndarray, shape (n,)
        The offsets, s (read-only).
    """

    def __init__(self, offsets: Any) -> None:
        off = np.array(offsets, dtype=float)
        if off.ndim != 1 or off.size < 1 or not np.isfinite(off).all() or np.any(np.diff(off) < 0):
            raise ParameterError(f"offsets must be a finite, non-decreasing 1-D array of times in s, got {offsets!r}")
        off.setflags(write=False)
        self.offsets = off

    def __call__(
        self, t: float, *, acceleration: bool = True
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:  # pragma: no cover - every window defines it
        """Times (n,), reference (n, 12), acceleration (n, 3) or None.

        At ``t + offsets``.

        Parameters
        ----------
        t : float
            The window's start, s.
        acceleration : bool
            Also the accelerations, m/s^2 (else ``None``).
        """
        raise NotImplementedError

    def hold(self) -> None:
        """Keep the latest call's arrays: the next call leaves them."""


class GenericWindow(ReferenceWindow):
    """Any reference's window: its ``evaluate`` at ``t + offsets``.

    Or its ``sample`` when no accelerations are asked for.

    Returns new arrays on each call (so :meth:`hold` has nothing to do).

    Parameters
    ----------
    reference : Reference
        The reference.
    offsets : array_like, shape (n,)
        As :class:`ReferenceWindow`.
    """

    def __init__(self, reference: Any, offsets: Any) -> None:
        super().__init__(offsets)
        self.reference = reference

    def __call__(self, t: float, *, acceleration: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Times, reference and acceleration at ``t + offsets``.

        New arrays on each call.

        Parameters
        ----------
        t : float
            The window's start, s.
        acceleration : bool
            Also the accelerations (``reference.evaluate``); else ``reference.sample`` alone.
        """
        times = t + self.offsets
        if acceleration:
            X, A = self.reference.evaluate(times)
            return times, X, A
        return times, self.reference.sample(times), None


class FunctionWindow(ReferenceWindow):
    """A trajectory's window: one Function of the window's time.

    Evaluated into arrays the window owns.

    Two sets of arrays take turns: a call writes into the set not held (:meth:`hold`), so the
    arrays a caller keeps stay valid however many calls follow, with no copies.

    Parameters
    ----------
    function : casadi.Function
        ``(t) -> (x_ref[12], a[3])`` at one time (a trajectory's ``function``).
    offsets : array_like, shape (n,)
        As :class:`ReferenceWindow`.
    compiled : bool or "auto"
        Evaluate compiled C (:func:`quadx.compile_cache.maybe_compile`; the same values to the
        last bit) or CasADi's virtual machine.

    Attributes
    ----------
    window_function : casadi.Function
        ``(t) -> (times[n], X[12 x n], A[3 x n])`` (:func:`window_function`).
    compiled : bool
        Whether :attr:`window_function` runs compiled C.
    """

    def __init__(self, function: ca.Function, offsets: Any, *, compiled: bool | Literal["auto"] = False) -> None:
        super().__init__(offsets)
        fun = window_function(function, tuple(self.offsets.tolist()))
        self.window_function, self.compiled = maybe_compile(fun, compiled)
        n = self.offsets.size
        self._sets = []
        for _ in range(2):
            # Column-major (12, n) and (3, n) outputs are row-major (n, 12) and (n, 3) arrays.
            t, times, X, A = np.zeros(1), np.zeros(n), np.zeros((n, NX)), np.zeros((n, 3))
            buf, run = self.window_function.buffer()
            buf.set_arg(0, memoryview(t))
            for i, a in enumerate((times, X, A)):
                buf.set_res(i, memoryview(a))
            self._sets.append((t, run, times, X, A, buf))
        self._next = 0  # the set the next call writes
        self._last = 0  # the set of the latest call

    def __call__(self, t: float, *, acceleration: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Times, reference and acceleration at ``t + offsets``.

        The window's own arrays: the next call overwrites them unless :meth:`hold` is called.

        Parameters
        ----------
        t : float
            The window's start, s.
        acceleration : bool
            Return the accelerations too (they are computed either way).
        """
        self._last = i = self._next
        tb, run, times, X, A, _ = self._sets[i]
        tb[0] = t
        run()
        return times, X, (A if acceleration else None)

    def hold(self) -> None:
        """Keep the latest call's arrays; the next call uses the others."""
        self._next = 1 - self._last


@lru_cache(maxsize=32)
def window_function(function: ca.Function, offsets: tuple[float, ...]) -> ca.Function:
    """``(t) -> (times, X, A)``: ``function`` at ``t + o`` for each offset.

    Expanded to SX; ``times`` are the ``t + o`` (s).

    Parameters
    ----------
    function : casadi.Function
        ``(t) -> (x_ref[12], a[3])`` at one time.
    offsets : tuple of float
        The offsets, s.
    """
    t = ca.SX.sym("t")
    # t + o: the same double addition as numpy's t + offsets (and t + 0 is t itself).
    times = [t + o for o in offsets]
    out = [function(tk) for tk in times]
    X = ca.horzcat(*[x for x, _ in out])
    A = ca.horzcat(*[a for _, a in out])
    name = f"{function.name()}_window"
    return ca.Function(name, [t], [ca.vertcat(*times), X, A], ["t"], ["times", "X", "A"]).expand()


def reference_window(reference: Any, offsets: Any, *, compiled: bool | Literal["auto"] = False) -> ReferenceWindow:
    """The window of ``reference`` at ``offsets``.

    Its own ``window(offsets)`` if it has one, else the generic one.

    Parameters
    ----------
    reference : Reference
        The reference (see :func:`quadx.reference.as_reference` for plain callables).
    offsets : array_like, shape (n,)
        Offsets from the window's time, s, non-decreasing.

    compiled : bool or "auto"
        For a reference with its own window: whether it evaluates compiled C
        (:func:`quadx.compile_cache.maybe_compile`).

    Returns
    -------
    ReferenceWindow
        Called as ``window(t) -> (times (n,), X (n, 12), A (n, 3))``; the arrays may be the
        window's own, overwritten by its next call unless :meth:`ReferenceWindow.hold` is called.

    Examples
    --------
    >>> import numpy as np
    >>> from quadx.reference import figure8_reference
    >>> ref = figure8_reference()
    >>> offsets = 0.05 * np.arange(21)
    >>> times, X, A = reference_window(ref, offsets)(1.0)
    >>> bool(np.array_equal(X, ref.sample(1.0 + offsets))), bool(np.array_equal(times, 1.0 + offsets))
    (True, True)
    """
    make = getattr(reference, "window", None)
    if callable(make):
        return make(offsets, compiled=compiled)
    return GenericWindow(reference, offsets)
