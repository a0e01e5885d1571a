"""Ergodic, feedback-driven access control (paper Sec. II).

The loop of the paper's Fig. "interconnection", one sample per control period (1 s):

    arrivals --classify--> class c --p_c(pi)--> admitted? --count--> y --F--> yhat
        ^                                                                      |
        +------------------------- pi <--C-- e = r - yhat <--------------------+

* ``C`` is any *stable* LTI SISO controller ([`LTIController`][momentum_highway.controllers.access.LTIController]); the paper uses a lag
  controller ([`LagController`][momentum_highway.controllers.access.LagController]) because the PI pole at z = 1 breaks the ergodicity result
  the design rests on (Fioravanti et al. 2019, Theorem 12).
* ``F`` is any stable LTI filter; the paper uses a causal 20-sample moving average in veh/min
  ([`MovingAverageFilter`][momentum_highway.controllers.access.MovingAverageFilter]).
* ``p_c`` is a per-class logistic admission probability ([`LogisticAdmission`][momentum_highway.controllers.access.LogisticAdmission]).

Everything here is engine-agnostic numpy: nothing imports a simulator, so highway-env, the fast
batched engine and SUMO drive the same code. Every stateful block carries an optional leading
``batch_shape`` so that a Monte Carlo batch of independent runs advances in one vectorised call.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from momentum_highway._validation import (
    as_finite,
    as_float_array,
    as_positive,
    as_scalar,
)
from momentum_highway.memory import check_memory
from momentum_highway.physics import MomentumClasses
from momentum_highway.scenarios import AccessControlConfig, LogisticParams, check_logistic

__all__ = [
    "LTIController",
    "LagController",
    "FIRFilter",
    "MovingAverageFilter",
    "LogisticAdmission",
    "ErgodicAccessController",
]


def _batch_shape(batch_shape: Sequence[int] | int) -> tuple[int, ...]:
    try:
        shape = ((batch_shape,) if isinstance(batch_shape, (int, np.integer))
                 else tuple(batch_shape))
    except TypeError:  # 2.5, None: not a shape
        shape = (batch_shape,)
    if any(not isinstance(n, (int, np.integer)) or isinstance(n, bool) or n < 1 for n in shape):
        raise ValueError(f"batch_shape must be a tuple of ints >= 1 (got {batch_shape!r})")
    return tuple(int(n) for n in shape)


def _check_state_memory(name: str, values_per_run: float, batch_shape: tuple[int, ...]) -> None:
    """Refuse a block whose state arrays (8-byte floats) would not fit, before allocating."""
    runs = math.prod(batch_shape)
    check_memory(8.0 * values_per_run * runs,
                 f"{name} ({values_per_run:.3g} values per run x {runs:.3g} runs)",
                 "a shorter filter or a smaller batch_shape")


def _coefficients(name: str, value: ArrayLike) -> np.ndarray:
    arr = as_finite(name, value)
    if arr.ndim > 1 or arr.size == 0:
        raise ValueError(f"{name} must be a non-empty 1-D sequence of coefficients (got {value!r})")
    return arr.ravel()


def _out(x: np.ndarray):
    return float(x) if np.ndim(x) == 0 else x


@runtime_checkable
class SISOSystem(Protocol):
    """What [`ErgodicAccessController`][momentum_highway.controllers.access.ErgodicAccessController] needs from its controller and its filter."""

    batch_shape: tuple[int, ...]

    def step(self, u: ArrayLike): ...

    def reset(self) -> None: ...


class _DiscreteLTI:
    """Shared state machine of every causal LTI block here: transposed direct form II.

    Transposed direct form II keeps max(len(b), len(a)) - 1 state values per run and computes
    exactly the difference equation a0 y[k] + a1 y[k-1] + ... = b0 u[k] + b1 u[k-1] + ...
    with zero initial conditions (u[k] = y[k] = 0 for k < 0), which is what the paper's
    recurrences assume when they start at k = 0.
    """

    def __init__(self, b: np.ndarray, a: np.ndarray, batch_shape: Sequence[int] | int):
        n = max(b.size, a.size)
        _check_state_memory("the LTI state", n, _batch_shape(batch_shape))
        self._b = np.pad(b, (0, n - b.size)) / a[0]
        self._a = np.pad(a, (0, n - a.size)) / a[0]
        self.batch_shape = _batch_shape(batch_shape)
        # The state is (order, *batch_shape): each delay's values of every run contiguous, so
        # the step's shift and products run over whole rows (a third of its cost in a batch).
        self._z = np.zeros((n - 1, *self.batch_shape))
        # b[1:] and a[1:] as columns against that state
        self._b_rest = self._b[1:].reshape(-1, *(1,) * len(self.batch_shape))
        self._a_rest = self._a[1:].reshape(-1, *(1,) * len(self.batch_shape))

    @property
    def b(self) -> np.ndarray:
        """Numerator coefficients, normalised by a0 and padded to the order of the system."""
        return self._b.copy()

    @property
    def a(self) -> np.ndarray:
        """Denominator coefficients, normalised so that a[0] == 1."""
        return self._a.copy()

    @property
    def order(self) -> int:
        return self._z.shape[0]

    def reset(self) -> None:
        """Back to zero initial conditions (every run of the batch)."""
        self._z[...] = 0.0

    def _input(self, name: str, u: ArrayLike) -> np.ndarray:
        u = as_finite(name, u)
        try:
            return np.broadcast_to(u, self.batch_shape)
        except ValueError:
            raise ValueError(
                f"{name} must have shape batch_shape={self.batch_shape} (got shape {u.shape})"
            ) from None

    def _advance(self, u: np.ndarray, where: np.ndarray | None = None) -> np.ndarray:
        """One sample for every run; runs with ``where == False`` keep their state untouched.

        ``where`` lets one run of a batch advance on its own (see
        [`ErgodicAccessController.step`][momentum_highway.controllers.access.ErgodicAccessController.step] with ``run_index``).
        """
        b, z = self._b, self._z
        order = z.shape[0]
        y = np.asarray(b[0] * u + (z[0] if order else 0.0), dtype=float)
        if order:
            new = self._b_rest * u - self._a_rest * y
            new[:-1] += z[1:]
            if where is None:
                self._z = new
            else:
                self._z = np.where(where, new, z)
        return y


class LTIController(_DiscreteLTI):
    """Stable discrete-time SISO controller C(z) = (b0 + b1 z^-1 + ...) / (a0 + a1 z^-1 + ...).

    The ergodicity guarantee behind the access gate (paper Sec. II-C) needs C to be stable, so a
    controller whose denominator has a root on or outside the unit circle (a PI integrator, an
    unstable pole) is refused at construction, not discovered as drift in a long run.

    Parameters
    ----------
    b : array_like
        Numerator coefficients ``b0, b1, ...`` (finite, 1-D, non-empty).
    a : array_like
        Denominator coefficients ``a0, a1, ...`` (finite, 1-D, non-empty, ``a0 != 0``); every
        pole strictly inside the unit circle.
    batch_shape : int or tuple of int, default ()
        Independent copies run in lockstep; ``()`` for one.

    Raises
    ------
    ValueError
        For coefficients that are not a finite 1-D sequence, ``a0 == 0``, a pole on or outside
        the unit circle, or a bad ``batch_shape``.

    Examples
    --------
    >>> c = LTIController([1.0], [1.0, -0.5])
    >>> c.step(1.0), c.step(0.0)
    (1.0, 0.5)
    """

    def __init__(self, b: ArrayLike, a: ArrayLike, batch_shape: Sequence[int] | int = ()):
        b = _coefficients("b", b)
        a = _coefficients("a", a)
        if a[0] == 0:
            raise ValueError(f"a[0] must be nonzero, the controller must be causal (got a={a.tolist()})")
        # Poles are the roots of a0 z^N + a1 z^(N-1) + ... + aN (C(z) multiplied by z^N).
        poles = np.roots(a) if a.size > 1 else np.empty(0)
        mags = np.abs(poles)
        if np.any(mags >= 1.0):
            bad = ", ".join(f"{m:.6g}" for m in mags[mags >= 1.0])
            raise ValueError(
                f"a: every pole of C(z) must be strictly inside the unit circle (|p| < 1) for the "
                f"ergodic access loop; got a={a.tolist()} with pole magnitudes {bad}"
            )
        super().__init__(b, a, batch_shape)
        self.poles = poles

    def step(self, e: ArrayLike):
        """Feed the error e[k] and return pi[k].

        Parameters
        ----------
        e : float or array_like
            The error, finite; a scalar or shape ``batch_shape`` (broadcast to it).

        Returns
        -------
        float or numpy.ndarray
            pi[k]: a float when unbatched, else shape ``batch_shape``.

        Raises
        ------
        ValueError
            For a value that is not finite, or a shape that does not broadcast to
            ``batch_shape``.
        """
        return _out(self._advance(self._input("e", e)))

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(b={self._b.tolist()}, a={self._a.tolist()}, "
                f"batch_shape={self.batch_shape})")


class LagController(LTIController):
    """The paper's lag controller pi[k] = beta pi[k-1] + kappa (e[k] - alpha e[k-1]).

    C(z) = kappa (1 - alpha z^-1) / (1 - beta z^-1): one pole at z = beta, so |beta| < 1 is the
    stability condition; beta = 1 is exactly the PI controller the paper warns against. Its DC
    gain kappa (1 - alpha) / (1 - beta) (10 with the paper's 0.9 / 0.99 / 1) sets how small the
    steady-state flow error is, since unlike a PI it does not drive the error to zero.

    Parameters
    ----------
    alpha : float
        The zero (finite).
    beta : float
        The pole, ``|beta| < 1``.
    kappa : float
        The gain (finite).
    batch_shape : int or tuple of int, default ()
        Independent copies run in lockstep; ``()`` for one.

    Raises
    ------
    ValueError
        For a value that is not a finite number, ``|beta| >= 1``, or a bad ``batch_shape``.

    Examples
    --------
    >>> c = LagController(0.9, 0.99, 1.0)
    >>> round(c.step(1.0), 3), round(c.step(1.0), 3)
    (1.0, 1.09)
    """

    def __init__(
        self, alpha: float, beta: float, kappa: float, batch_shape: Sequence[int] | int = ()
    ):
        alpha = as_scalar("alpha", alpha)
        beta = as_scalar("beta", beta)
        kappa = as_scalar("kappa", kappa)
        if abs(beta) >= 1.0:
            why = " (beta = 1 is the PI pole at z = 1)" if beta == 1.0 else ""
            raise ValueError(
                f"beta must satisfy |beta| < 1 so the controller pole z = beta is strictly inside "
                f"the unit circle{why}; got beta={beta!r}"
            )
        self.alpha, self.beta, self.kappa = alpha, beta, kappa
        super().__init__([kappa, -kappa * alpha], [1.0, -beta], batch_shape)

    def __repr__(self) -> str:
        return (f"LagController(alpha={self.alpha}, beta={self.beta}, kappa={self.kappa}, "
                f"batch_shape={self.batch_shape})")


class FIRFilter(_DiscreteLTI):
    """Causal FIR filter yhat[k] = sum_j taps[j] x[k-j]; always stable, so always admissible.

    Parameters
    ----------
    taps : array_like
        The coefficients ``taps[0], taps[1], ...`` (finite, 1-D, non-empty).
    batch_shape : int or tuple of int, default ()
        Independent copies run in lockstep; ``()`` for one.

    Raises
    ------
    ValueError
        For taps that are not a finite 1-D sequence, or a bad ``batch_shape``.
    """

    def __init__(self, taps: ArrayLike, batch_shape: Sequence[int] | int = ()):
        taps = _coefficients("taps", taps)
        super().__init__(taps, np.ones(1), batch_shape)

    @property
    def taps(self) -> np.ndarray:
        """The filter's coefficients (a copy)."""
        return self._b.copy()

    def step(self, x: ArrayLike):
        """Feed x[k] and return the filtered value.

        Parameters
        ----------
        x : float or array_like
            The input, finite; a scalar or shape ``batch_shape`` (broadcast to it).

        Returns
        -------
        float or numpy.ndarray
            yhat[k]: a float when unbatched, else shape ``batch_shape``.

        Raises
        ------
        ValueError
            For a value that is not finite, or a shape that does not broadcast to
            ``batch_shape``.
        """
        return _out(self._advance(self._input("x", x)))

    def __repr__(self) -> str:
        return f"FIRFilter(taps={self._b.tolist()}, batch_shape={self.batch_shape})"


class MovingAverageFilter(FIRFilter):
    """The paper's measurement filter yhat[k] = scale / H * sum_{j=k-H+1..k} y[j].

    With y the admissions per 1 s step, scale = 60 turns the window mean into veh/min, the unit of
    the reference r. The history before k = 0 counts as zero, so yhat ramps up over the first H
    samples (y = [1, 0, 1] with H = 20 gives 3, 3, 6 veh/min).

    Parameters
    ----------
    window : int, default 20
        The window H, samples (>= 1).
    batch_shape : int or tuple of int, default ()
        Independent copies run in lockstep; ``()`` for one.
    scale : float, default 60.0
        Factor on the window mean (> 0): 60 turns admissions per 1 s step into veh/min.

    Raises
    ------
    ValueError
        For a window that is not an int >= 1, a scale that is not finite and > 0, a bad
        ``batch_shape``, or a window whose taps would not fit in memory.

    Examples
    --------
    >>> f = MovingAverageFilter(20)
    >>> [f.step(y) for y in (1, 0, 1)]
    [3.0, 3.0, 6.0]
    """

    def __init__(
        self, window: int = 20, batch_shape: Sequence[int] | int = (), scale: float = 60.0
    ):
        if isinstance(window, bool) or not isinstance(window, (int, np.integer)) or window < 1:
            raise ValueError(f"window must be an int >= 1 (got {window!r})")
        # taps, b and a (3 x window) before the state: the taps are allocated first.
        _check_state_memory(f"window = {window}: the moving average", 3.0 * window, ())
        self.window = int(window)
        self.scale = as_scalar("scale", scale, as_positive)
        super().__init__(np.full(self.window, self.scale / self.window), batch_shape)

    def __repr__(self) -> str:
        return (f"MovingAverageFilter(window={self.window}, batch_shape={self.batch_shape}, "
                f"scale={self.scale})")


def _check_pi(pi: ArrayLike) -> np.ndarray:
    pi = as_float_array("pi", pi)
    if np.any(np.isnan(pi)):
        raise ValueError(f"pi must not be NaN (got {pi!r})")
    return pi


def _logistic(pi: np.ndarray, delta_l, delta_u, lam, pi0) -> np.ndarray:
    """delta_l + delta_u / (1 + exp(-lam (pi - pi0))), broadcasting the parameters with ``pi``
    (one class's numbers, or one array per parameter for every class at once)."""
    with np.errstate(over="ignore", invalid="ignore"):
        z = lam * (pi - pi0)
    return delta_l + delta_u * _sigmoid(z)


def _sigmoid(z: np.ndarray) -> np.ndarray:
    """1 / (1 + exp(-z)) without overflow: exp only ever sees -|z| <= 0."""
    with np.errstate(under="ignore"):  # exp(-800) -> 0 is the right answer, not an error
        ez = np.exp(-np.abs(z))
    denominator = 1.0 + ez
    return np.where(z >= 0, 1.0 / denominator, ez / denominator)


class LogisticAdmission:
    r"""Admission probability $p(\pi) = \delta_l + \dfrac{\delta_u}{1 + e^{-\lambda (\pi - \pi_0)}}$.

    p ranges over [delta_l, delta_l + delta_u]; both ends must be probabilities. delta_l > 0
    keeps every class admissible now and then (the paper's stochastic fairness), pi0 shifts the
    class along the pi axis (a smaller pi0 means priority), lam > 0 makes p increase with pi, so
    a positive error (too little flow) raises every class's chance.

    Parameters
    ----------
    delta_l : float
        The lowest admission probability $\delta_l$ (in [0, 1]).
    delta_u : float
        The range $\delta_u$ above it ($\delta_l + \delta_u \le 1$).
    lam : float
        The slope $\lambda$ (> 0), per unit of $\pi$.
    pi0 : float
        The midpoint $\pi_0$: a smaller one means priority.

    Raises
    ------
    ValueError
        For bounds that are not probabilities, or ``lam <= 0``.

    Examples
    --------
    >>> p = LogisticAdmission(0.05, 0.9, 1.0, 0.0)
    >>> round(p.probability(0.0), 3), round(p.probability(float("inf")), 3)
    (0.5, 0.95)
    """

    def __init__(self, delta_l: float, delta_u: float, lam: float, pi0: float):
        self.delta_l, self.delta_u, self.lam, self.pi0 = check_logistic(
            delta_l, delta_u, lam, pi0)

    @classmethod
    def from_params(cls, params: LogisticParams) -> LogisticAdmission:
        """The admission function of a preset's logistic parameters.

        Parameters
        ----------
        params : LogisticParams
            A [`LogisticParams`][momentum_highway.scenarios.LogisticParams].

        Returns
        -------
        LogisticAdmission

        Raises
        ------
        ValueError
            When ``params`` is not a ``LogisticParams``.
        """
        if not isinstance(params, LogisticParams):
            raise ValueError(f"params must be a scenarios.LogisticParams (got {params!r})")
        return cls(params.delta_l, params.delta_u, params.lam, params.pi0)

    @property
    def bounds(self) -> tuple[float, float]:
        """(infimum, supremum) of p over pi."""
        return self.delta_l, self.delta_l + self.delta_u

    def probability(self, pi: ArrayLike):
        """p(pi), broadcasting over ``pi``.

        Parameters
        ----------
        pi : float or array_like
            The controller output; +-inf are allowed (they give the bounds).

        Returns
        -------
        float or numpy.ndarray
            The admission probability, in [``delta_l``, ``delta_l + delta_u``]; a float for
            scalar input.

        Raises
        ------
        ValueError
            For a NaN ``pi``.
        """
        return _out(_logistic(_check_pi(pi), self.delta_l, self.delta_u, self.lam, self.pi0))

    def __repr__(self) -> str:
        return (f"LogisticAdmission(delta_l={self.delta_l}, delta_u={self.delta_u}, "
                f"lam={self.lam}, pi0={self.pi0})")


def _check_generator(name: str, rng: object) -> None:
    # One uniform per vehicle is drawn from it: 42 or a seed would fail deep inside.
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"{name} must be a numpy.random.Generator, e.g. "
                         f"np.random.default_rng(seed) (got {rng!r})")


def _drive(block: SISOSystem, u: np.ndarray, active: np.ndarray | None) -> np.ndarray:
    """Advance a controller or filter; blocks from this module also support masked runs."""
    if isinstance(block, _DiscreteLTI):
        return block._advance(u, active)
    if active is not None:
        raise ValueError(
            f"{type(block).__name__} cannot advance a single run of a batch; use step_batch or "
            f"a block from momentum_highway.controllers.access"
        )
    return np.asarray(block.step(u), dtype=float)


class _History:
    """Growable per-run record; each run has its own step counter so runs may advance alone."""

    def __init__(self, n_runs: int, n_classes: int):
        self.n_runs, self.n_classes = n_runs, n_classes
        self.reset()

    def reset(self) -> None:
        cap = 256
        n, c = self.n_runs, self.n_classes
        self.count = np.zeros(self.n_runs, dtype=np.int64)
        #: every run has taken the same number of steps (none advanced alone yet)
        self.lockstep = True
        self.data = {
            "e": np.zeros((cap, n)), "pi": np.zeros((cap, n)),
            "y": np.zeros((cap, n)), "yhat": np.zeros((cap, n)),
            "requested_per_class": np.zeros((cap, n, c), dtype=np.int64),
            "admitted_per_class": np.zeros((cap, n, c), dtype=np.int64),
        }

    def record(self, active: np.ndarray, **values: np.ndarray) -> None:
        """Append ``values`` (flattened to (n_runs, ...)) for the runs where ``active``
        (None: every run)."""
        cap = next(iter(self.data.values())).shape[0]
        if active is None and self.lockstep:
            # every run at the same row: one row of each array
            row = int(self.count[0]) if self.n_runs else 0
            if row >= cap:
                self._grow(cap)
            for key, val in values.items():
                self.data[key][row] = val
            self.count += 1
            return
        idx = np.arange(self.n_runs) if active is None else np.flatnonzero(active)
        if idx.size == 0:
            return
        if idx.size < self.n_runs:
            self.lockstep = False
        if self.count[idx].max() >= cap:
            self._grow(cap)
        rows = self.count[idx]
        for key, val in values.items():
            self.data[key][rows, idx] = val[idx]
        self.count[idx] += 1

    def _grow(self, cap: int) -> None:
        """Double the rows of every array."""
        for key, arr in self.data.items():
            grown = np.zeros((2 * cap, *arr.shape[1:]), dtype=arr.dtype)
            grown[:cap] = arr
            self.data[key] = grown

    def get(self, key: str, batch_shape: tuple[int, ...]) -> np.ndarray:
        if np.any(self.count != self.count[0]):
            raise ValueError(
                f"runs have taken different numbers of steps ({self.count.min()}..."
                f"{self.count.max()}); use run_history(run_index) for a single run"
            )
        steps = int(self.count[0])
        arr = self.data[key][:steps]
        return arr.reshape(steps, *batch_shape, *arr.shape[2:]).copy()

    def get_run(self, key: str, run: int) -> np.ndarray:
        return self.data[key][: self.count[run], run].copy()


class ErgodicAccessController:
    r"""The paper's access gate (Sec. II-B, algorithm steps 1-5) around a controller and a filter.

    Per control step k:

    1. every vehicle reaching the gate is classified by its rho_max and admitted with probability
       ``admissions[class].probability(pi)``, where pi is the controller output of the *previous*
       step (0 before the first step) - the loop is causal, no algebraic loop;
    2. y[k] = number admitted; yhat[k] = F{y}[k] (veh/min); e[k] = r - yhat[k];
    3. pi[k] = C{e}[k] becomes the pi of step k + 1.

    In the paper's indexing a vehicle decided with pi[k] appears in y[k+1]; here it is counted in
    the y of the step that decided it, and pi[k] acts at step k+1. The loop is the same (one
    sample of delay from pi to the pi it causes), only the label of y moves by one.

    ``batch_shape`` runs independent copies in lockstep ([`step_batch`][momentum_highway.controllers.access.ErgodicAccessController.step_batch]); one vectorised
    function serves the batched and the single-run [`step`][momentum_highway.controllers.access.ErgodicAccessController.step].

    Parameters
    ----------
    reference : float
        The reference admitted flow $r$, veh/min (> 0).
    controller : SISOSystem
        The controller $C$ from the error $e$ to $\pi$, e.g. a
        [`LagController`][momentum_highway.controllers.access.LagController].
    filter : SISOSystem
        The filter $F$ from admitted vehicles per step to $\hat y$ (veh/min), e.g. a
        [`MovingAverageFilter`][momentum_highway.controllers.access.MovingAverageFilter].
    classes : MomentumClasses
        The momentum classes ([`MomentumClasses`][momentum_highway.physics.MomentumClasses]).
    admissions : sequence of LogisticAdmission
        One admission function per class.
    batch_shape : int or tuple of int
        Independent copies run in lockstep; ``()`` for one.

    Raises
    ------
    ValueError
        For a reference that is not > 0, or a number of admissions that does not match the
        classes.

    Examples
    --------
    The access study's gate (reference 9 veh/min) deciding one control period's vehicles:

    >>> import numpy as np
    >>> from momentum_highway.scenarios import ACCESS_CONTROL_PAPER
    >>> gate = ErgodicAccessController.from_config(ACCESS_CONTROL_PAPER)
    >>> gate.classes.names
    ['I', 'II', 'III']
    >>> admitted = gate.step(np.array([5e3, 5e4, 6e5]), np.random.default_rng(0))
    >>> admitted.shape, admitted.dtype
    ((3,), dtype('bool'))
    """

    def __init__(
        self,
        reference: float,
        controller: SISOSystem,
        filter: SISOSystem,  # the paper's name for F; shadows the builtin only here
        classes: MomentumClasses,
        admissions: Sequence[LogisticAdmission],
        batch_shape: Sequence[int] | int = (),
    ):
        self.reference = as_scalar("reference", reference, as_positive)
        self.batch_shape = _batch_shape(batch_shape)
        if not isinstance(classes, MomentumClasses):
            raise ValueError(f"classes must be a physics.MomentumClasses (got {classes!r})")
        if isinstance(admissions, (str, bytes)) or not isinstance(admissions, Iterable):
            raise ValueError(f"admissions must be a sequence of LogisticAdmission, one per "
                             f"class (got {admissions!r})")
        admissions = tuple(admissions)
        for k, adm in enumerate(admissions):
            if not callable(getattr(adm, "probability", None)):
                raise ValueError(f"admissions[{k}] must be a LogisticAdmission (anything with "
                                 f"probability(pi)), got {adm!r}")
        if len(admissions) != classes.n_classes:
            raise ValueError(
                f"admissions must have one LogisticAdmission per momentum class "
                f"({classes.n_classes}), got {len(admissions)}"
            )
        for name, block in (("controller", controller), ("filter", filter)):
            if not isinstance(block, SISOSystem):  # batch_shape, step(u), reset()
                raise ValueError(f"{name} must be a SISO block with batch_shape, step(u) and "
                                 f"reset(), e.g. an LTIController (got {block!r})")
            shape = tuple(getattr(block, "batch_shape", self.batch_shape))
            if shape != self.batch_shape:
                raise ValueError(
                    f"{name}.batch_shape {shape} must equal batch_shape {self.batch_shape}"
                )
        self.controller = controller
        self.filter = filter
        self.classes = classes
        self.admissions = admissions
        self.n_runs = math.prod(self.batch_shape)
        # The history starts with room for 256 steps: (4 + 2 x classes) values per step.
        _check_state_memory("the access controller's history", 256 * (4 + 2 * self.n_classes),
                            self.batch_shape)
        self._history = _History(self.n_runs, classes.n_classes)
        self._pi_now = np.zeros(self.batch_shape)
        #: the admissions whose logistic parameters ``_params`` holds (``_logistic_params``)
        self._params_of: tuple | None = None
        self._params: tuple[np.ndarray, ...] = ()
        #: (n_runs, 1): each run's index, and its first bin of the flat per-class counts
        self._run_col = np.arange(self.n_runs)[:, None]
        self._class_base = self._run_col * classes.n_classes

    @classmethod
    def from_config(
        cls, cfg: AccessControlConfig, batch_shape: Sequence[int] | int = ()
    ) -> ErgodicAccessController:
        """Lag controller + moving average + momentum classes + logistics from a preset.

        The filter scale is 60 / cfg.period so that yhat stays in veh/min (the unit of r) for
        any control period, and equals the paper's 60 / H for 1 s steps.

        Parameters
        ----------
        cfg : AccessControlConfig
            The preset ([`AccessControlConfig`][momentum_highway.scenarios.AccessControlConfig]).
        batch_shape : int or tuple of int, default ()
            Independent copies run in lockstep; ``()`` for one.

        Returns
        -------
        ErgodicAccessController

        Raises
        ------
        ValueError
            For a bad ``batch_shape``, or state that would not fit in memory.
        """
        return cls(
            reference=cfg.reference_veh_per_min,
            controller=LagController(cfg.alpha, cfg.beta, cfg.kappa, batch_shape),
            filter=MovingAverageFilter(cfg.filter_window, batch_shape, 60.0 / cfg.period),
            classes=MomentumClasses(cfg.class_boundaries),
            admissions=[LogisticAdmission.from_params(p) for p in cfg.logistics],
            batch_shape=batch_shape,
        )

    @property
    def n_classes(self) -> int:
        """The number of momentum classes."""
        return self.classes.n_classes

    @property
    def current_pi(self):
        """The pi the next step will use to admit (0 before the first step)."""
        return _out(self._pi_now.copy())

    def probabilities(self, pi: ArrayLike) -> np.ndarray:
        """Admission probability of every class at ``pi``.

        Parameters
        ----------
        pi : float or array_like
            The controller output (not NaN).

        Returns
        -------
        numpy.ndarray
            Shape (*pi.shape, n_classes).

        Raises
        ------
        ValueError
            For a NaN ``pi``.
        """
        # Every class at once: the logistic of each class's parameters, elementwise as each
        # LogisticAdmission.probability evaluates it.
        return _logistic(_check_pi(pi)[..., None], *self._logistic_params())

    def _logistic_params(self) -> tuple[np.ndarray, ...]:
        """delta_l, delta_u, lam and pi0 of every class, one array each: gathered once for
        the admissions (not at every step: their gathering cost as much as the logistic)."""
        adm = self.admissions
        if self._params_of is not adm:
            self._params = tuple(np.array([getattr(a, k) for a in adm], dtype=float)
                                 for k in ("delta_l", "delta_u", "lam", "pi0"))
            self._params_of = adm
        return self._params

    def reset(self) -> None:
        """Zero the controller, filter, pi and the history (the paper's initial condition)."""
        self.controller.reset()
        self.filter.reset()
        self._pi_now = np.zeros(self.batch_shape)
        self._history.reset()

    # ----------------------------------------------------------------- the one code path
    def _advance(
        self, rho: np.ndarray, valid: np.ndarray, u: np.ndarray, active: np.ndarray | None
    ) -> np.ndarray:
        """One control step for all runs; arrays are (*batch_shape, max_arrivals)."""
        n, c = self.n_runs, self.n_classes
        if valid.any():
            probs = self.probabilities(self._pi_now).reshape(n, c)
            cls = np.asarray(self.classes.classify(np.where(valid, rho, 0.0)), dtype=np.int64)
            # each vehicle's bin (run, class) of the flat (runs x classes) counts
            bins = self._class_base + cls.reshape(n, -1)
            p = probs[self._run_col, cls.reshape(n, -1)].reshape(cls.shape)
            admitted = valid & (u < p)
            requested_pc = np.bincount(bins[valid.reshape(bins.shape)], minlength=n * c
                                       ).reshape(*valid.shape[:-1], c)
            admitted_pc = np.bincount(bins[admitted.reshape(bins.shape)], minlength=n * c
                                      ).reshape(*valid.shape[:-1], c)
            y = admitted.sum(axis=-1).astype(float)
        else:  # nobody at the gate: nothing to classify or admit
            _check_pi(self._pi_now)
            admitted = np.zeros(valid.shape, bool)
            requested_pc = np.zeros((*valid.shape[:-1], self.n_classes), np.int64)
            admitted_pc = requested_pc
            y = np.zeros(valid.shape[:-1])
        yhat = _drive(self.filter, y, active)
        e = self.reference - yhat
        pi = _drive(self.controller, e, active)
        self._pi_now = pi if active is None else np.where(active, pi, self._pi_now)
        flat = active.ravel() if active is not None else None
        self._history.record(
            flat,
            e=e.reshape(n), pi=pi.reshape(n), y=y.reshape(n), yhat=yhat.reshape(n),
            requested_per_class=requested_pc.reshape(n, c),
            admitted_per_class=admitted_pc.reshape(n, c),
        )
        return admitted

    def step_batch(
        self, rho_max: ArrayLike, valid: ArrayLike, rng_uniforms: ArrayLike
    ) -> np.ndarray:
        """Advance every run one step with pre-drawn uniforms.

        Vehicle j of a run is admitted iff valid[..., j] and u[..., j] < p(class, pi). Pre-drawn
        uniforms make a batch reproducible against unbatched runs fed the same numbers.

        Parameters
        ----------
        rho_max : array_like
            Shape (*batch_shape, max_arrivals): the vehicles' maximum momenta, kg m/s
            (finite and at least 0 where ``valid``; anything, even NaN, elsewhere).
        valid : array_like of bool
            The same shape: which entries are vehicles (the rest is padding).
        rng_uniforms : array_like
            The same shape: one uniform in [0, 1) per vehicle.

        Returns
        -------
        numpy.ndarray
            Bool, the same shape: admitted.

        Raises
        ------
        ValueError
            For shapes that differ or do not start with ``batch_shape``, a ``valid`` that is
            not boolean, or a momentum or uniform out of range where ``valid``.
        """
        rho = as_float_array("rho_max", rho_max)
        if np.asarray(valid).dtype != bool:  # 0.5 would silently count as True
            raise ValueError(f"valid must be booleans (got dtype {np.asarray(valid).dtype})")
        valid = np.asarray(valid)
        u = as_float_array("rng_uniforms", rng_uniforms)
        want = (*self.batch_shape, rho.shape[-1] if rho.ndim else -1)
        for name, arr in (("rho_max", rho), ("valid", valid), ("rng_uniforms", u)):
            if arr.ndim != len(self.batch_shape) + 1 or arr.shape != rho.shape \
                    or arr.shape[:-1] != self.batch_shape:
                raise ValueError(
                    f"{name} must have shape (*batch_shape, max_arrivals) = {want}, all three "
                    f"alike (got {arr.shape})"
                )
        # Only valid entries are read, so only they are checked (a few of a batch's entries).
        rho_v, u_v = rho[valid], u[valid]
        if not ((rho_v >= 0) & (rho_v < np.inf)).all():  # NaN fails both
            raise ValueError("rho_max must be finite and >= 0 where valid")
        if not ((u_v >= 0) & (u_v < 1)).all():  # NaN would silently refuse every vehicle
            raise ValueError("rng_uniforms must be in [0, 1) where valid")
        return self._advance(rho, valid, u, None)

    def step(
        self,
        rho_max: ArrayLike | Sequence[ArrayLike],
        rng: np.random.Generator | Sequence[np.random.Generator],
        run_index: int | tuple[int, ...] | None = None,
    ):
        """Advance one step, drawing exactly one uniform per vehicle from ``rng``, in order.

        * unbatched (``batch_shape == ()``): ``rho_max`` is the 1-D array of the rho_max of the
          vehicles at the gate this step (possibly empty); returns a bool array of that length.
        * batched, ``run_index=None``: ``rho_max`` is a sequence with one 1-D array per run (runs
          in C order of ``batch_shape``), ``rng`` one Generator (drawn run after run) or one per
          run; returns a list of bool arrays. All runs advance.
        * batched, ``run_index=i`` (int, or tuple into ``batch_shape``): only run i advances, with
          the arrivals ``rho_max`` and its own ``rng``; the other runs keep their state. This lets
          e.g. one simulator per run share a single batched controller; read per-run history
          with [`run_history`][momentum_highway.controllers.access.ErgodicAccessController.run_history] while the runs are out of step.

        Parameters
        ----------
        rho_max : array_like or sequence of array_like
            The maximum momenta of the vehicles at the gate, kg m/s (finite, >= 0): one 1-D
            array, or one per run (batched, ``run_index=None``).
        rng : numpy.random.Generator or sequence of numpy.random.Generator
            Where the uniforms come from: one Generator, or (batched, ``run_index=None``) one
            per run.
        run_index : int or tuple of int, optional
            Batched only: the one run to advance.

        Returns
        -------
        numpy.ndarray or list of numpy.ndarray
            Bool: admitted, one per vehicle; a list of one array per run when batched with
            ``run_index=None``.

        Raises
        ------
        ValueError
            For a momentum out of range, an ``rng`` that is not a Generator, a number of
            arrays or generators that does not match the runs, a ``run_index`` out of range, or
            one given to an unbatched controller.
        """
        if not self.batch_shape:
            if run_index is not None:
                raise ValueError("run_index must be None for an unbatched controller")
            rho = self._arrivals(rho_max)
            _check_generator("rng", rng)
            return self._advance(rho, np.ones(rho.shape, bool), rng.random(rho.size), None)

        n = self.n_runs
        if run_index is not None:
            flat_i = self._flat_index(run_index)
            _check_generator("rng", rng)
            per_run = [np.empty(0)] * n
            per_run[flat_i] = self._arrivals(rho_max)
            draws = [np.empty(0)] * n
            draws[flat_i] = rng.random(per_run[flat_i].size)
            active = np.zeros(n, dtype=bool)
            active[flat_i] = True
        else:
            per_run = [self._arrivals(r) for r in rho_max]
            if len(per_run) != n:
                raise ValueError(f"rho_max must hold one array per run ({n}), got {len(per_run)}")
            if isinstance(rng, np.random.Generator):
                rngs = [rng] * n
            elif isinstance(rng, Iterable):
                rngs = list(rng)
            else:
                rngs = [rng]
            if len(rngs) != n:
                raise ValueError(f"rng must be one Generator or one per run ({n}), got {len(rngs)}")
            for k, g in enumerate(rngs):
                _check_generator(f"rng[{k}]", g)
            draws = [g.random(r.size) for g, r in zip(rngs, per_run, strict=True)]
            active = None
        m = max(r.size for r in per_run)
        rho = np.zeros((n, m))
        u = np.ones((n, m))
        valid = np.zeros((n, m), dtype=bool)
        for j, (r, d) in enumerate(zip(per_run, draws, strict=True)):
            rho[j, : r.size], u[j, : r.size], valid[j, : r.size] = r, d, True
        shp = (*self.batch_shape, m)
        act = None if active is None else active.reshape(self.batch_shape)
        admitted = self._advance(rho.reshape(shp), valid.reshape(shp), u.reshape(shp), act)
        flat = admitted.reshape(n, m)
        if run_index is not None:
            return flat[flat_i, : per_run[flat_i].size].copy()
        return [flat[j, : r.size].copy() for j, r in enumerate(per_run)]

    def _flat_index(self, run_index: int | tuple[int, ...]) -> int:
        """The flat run number of ``run_index`` (an int, or a tuple into batch_shape)."""
        idx = run_index if isinstance(run_index, tuple) else (run_index,)
        shape = self.batch_shape or (1,)
        ok = (len(idx) in (1, len(shape))
              and all(isinstance(i, (int, np.integer)) and not isinstance(i, bool) for i in idx))
        if ok and len(idx) == 1:
            ok = -self.n_runs <= idx[0] < self.n_runs
        elif ok:
            ok = all(-m <= i < m for i, m in zip(idx, shape, strict=True))
        if not ok:
            raise ValueError(f"run_index must be an int in [0, {self.n_runs}) or a tuple into "
                             f"batch_shape {self.batch_shape} (got {run_index!r})")
        if len(idx) > 1:
            return int(np.ravel_multi_index(idx, shape))
        return int(np.arange(self.n_runs)[idx[0]])

    @staticmethod
    def _arrivals(rho_max: ArrayLike) -> np.ndarray:
        rho = as_float_array("rho_max", rho_max)
        if rho.ndim > 1:
            raise ValueError(f"rho_max of one run must be 1-D (got shape {rho.shape})")
        rho = rho.reshape(-1)
        if np.any(~np.isfinite(rho)) or np.any(rho < 0):
            raise ValueError(f"rho_max must be finite and >= 0 (got {rho!r})")
        return rho

    # ----------------------------------------------------------------- history
    @property
    def steps(self) -> int:
        """Number of steps taken (all runs, which must be in step)."""
        return int(self._history.get("y", self.batch_shape).shape[0])

    @property
    def e(self) -> np.ndarray:
        """Error r - yhat[k], veh/min; shape (steps, *batch_shape)."""
        return self._history.get("e", self.batch_shape)

    @property
    def pi(self) -> np.ndarray:
        """Controller output pi[k] computed at step k (it acts at step k + 1)."""
        return self._history.get("pi", self.batch_shape)

    @property
    def y(self) -> np.ndarray:
        """Vehicles admitted at step k."""
        return self._history.get("y", self.batch_shape)

    @property
    def yhat(self) -> np.ndarray:
        """Filtered admitted flow, veh/min."""
        return self._history.get("yhat", self.batch_shape)

    @property
    def requested_per_class(self) -> np.ndarray:
        """Vehicles of each class at the gate per step: (steps, *batch_shape, n_classes)."""
        return self._history.get("requested_per_class", self.batch_shape)

    @property
    def admitted_per_class(self) -> np.ndarray:
        """Vehicles of each class admitted per step: (steps, *batch_shape, n_classes)."""
        return self._history.get("admitted_per_class", self.batch_shape)

    def latest(self) -> dict[str, np.ndarray]:
        """e, pi, y and yhat of the newest step, each of shape batch_shape (runs in step).

        Constant time, unlike the history properties, which copy every step so far.

        Returns
        -------
        dict of str to numpy.ndarray
            ``e`` and ``yhat`` (veh/min), ``pi``, ``y`` (vehicles admitted).

        Raises
        ------
        ValueError
            Before the first step, or when the runs have taken different numbers of steps.
        """
        h = self._history
        if not h.count.size or h.count[0] == 0 or (
                not h.lockstep and h.count.min() != h.count.max()):
            raise ValueError("latest() needs every run to have taken the same number (>= 1) "
                             "of steps")
        row = int(h.count[0]) - 1
        return {k: h.data[k][row].reshape(self.batch_shape).copy()
                for k in ("e", "pi", "y", "yhat")}

    def run_history(self, run_index: int | tuple[int, ...]) -> dict[str, np.ndarray]:
        """History of one run (works when runs were advanced separately with ``run_index``).

        Parameters
        ----------
        run_index : int or tuple of int
            The run: an int, or a tuple into ``batch_shape``; 0 (or ``()``) when unbatched.

        Returns
        -------
        dict of str to numpy.ndarray
            ``e``, ``pi``, ``y``, ``yhat`` (steps,) and ``requested_per_class``,
            ``admitted_per_class`` (steps, n_classes), copies.

        Raises
        ------
        ValueError
            For a run index out of range.
        """
        idx = run_index if isinstance(run_index, tuple) else (run_index,)
        if not self.batch_shape:
            if idx not in ((), (0,)):
                raise ValueError("an unbatched controller has only run 0")
            flat_i = 0
        else:
            flat_i = self._flat_index(run_index)
        return {key: self._history.get_run(key, flat_i) for key in self._history.data}

    def __repr__(self) -> str:
        return (f"ErgodicAccessController(reference={self.reference}, controller={self.controller!r},"
                f" filter={self.filter!r}, classes={self.classes!r}, "
                f"admissions={list(self.admissions)!r}, batch_shape={self.batch_shape})")
