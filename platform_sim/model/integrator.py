"""Exact discretisation of a platform model, piecewise linear in its friction.

The platform models are stiff (bearing modes at 200-650 Hz, a 1 kHz current loop, a structural
mode) but linear except for friction, and even friction is linear in the state while its
pattern holds: a sliding contact's friction is ``-sgn(s_c) (F0 + sum_l D_l |load_l|)``, affine
in the state while its direction and the signs of its loads stay; a stuck contact's friction
is the constraint force that keeps its sliding velocity zero, affine in the state and inputs
while it stays within the static capacity. Hence:

- for each pattern met (stuck contacts, sliding directions, load signs) the closed-loop linear
  system, with the two current-loop lag states, is discretised exactly (``scipy.linalg.expm``
  of ``[[A_P, B], [0, 0]] t``, cached per pattern) over 1..``cells`` cells of a piece. Sliding
  and sticking are exact, whatever the stiffness and the substep length: no chatter, no creep.
- a load that changes sign is a kink of ``|load|``: the integrator steps to the last cell
  boundary before it, then through the cell that contains it with the old pattern plus a
  correction for the friction after the kink (``kink_integrals``). So is a load that dips
  through zero and back within one cell (the same sign at both ends, so no end of a map
  shows it): the loads are guarded like the contact signals (``GUARD_REACH``), and a cell
  whose guard fires gets the correction for the part of it between the two zeros.
- a contact that stops, reverses or breaks away: the cell in which it happens is followed
  exactly. Within it the state is the pattern's Taylor series in time (``taylor_terms``
  terms, to rounding), the first sign change of a sliding velocity, a stick slack or a load
  is root-found on that series, the state is taken there, and the pattern after the event
  (stuck if the holding force is within the static capacity, else sliding the other way; a
  breakaway slides the way the holding force gave up) runs on to the next event or the
  cell's end. Events are so located to rounding.

A period is cut into ``substeps`` equal substeps, and the one containing the command switch at
``switch_s`` (the computation delay's part within the period) is cut there, so that within
each piece the command is constant. The substep
length only bounds the cells and how finely held disturbances are sampled.

The common case, a pattern that holds through all of a period's pieces, is ``CommonPeriod``
(the integrator's ``common_period()``, which the machine's ``common_machine_period`` takes):
one map per piece and its checks, all or nothing. Every map is applied by ``apply_map`` (rows
summed in column order), so a period gives the same bits whichever path takes it. These are
typed by ``integrator.pxd`` and compiled (Cython); uncompiled, they run as the Python they are.
"""
import contextlib
import ctypes
import glob
import math
import os
from dataclasses import dataclass

import cython
import numpy as np
import scipy
import scipy.linalg


@cython.locals(i=cython.Py_ssize_t, j=cython.Py_ssize_t, total=cython.double)
def apply_map(matrix, w, out):
    """``out = matrix @ w[:columns]``, each row summed in column order."""
    if w.shape[0] < matrix.shape[1] or out.shape[0] != matrix.shape[0]:
        raise ValueError(f"apply_map: matrix ({matrix.shape[0]}, {matrix.shape[1]}), w"
                         f" ({w.shape[0]},) and out ({out.shape[0]},) do not fit")
    for i in range(matrix.shape[0]):
        total = 0.0
        for j in range(matrix.shape[1]):
            total += matrix[i, j] * w[j]
        out[i] = total


@cython.locals(i=cython.Py_ssize_t)
def common_cells(matrix, w, n, relevant, signs, series_width, z):
    """``z = matrix @ w``; whether the pattern holds throughout: the signs it needs at the end,
    ``(z[n + i] > 0) & relevant[i] == signs[i]``, and every clearance after ``series_width``
    above zero (a NaN is not)."""
    if not (relevant.shape[0] == signs.shape[0] and 0 <= n
            and n + signs.shape[0] <= z.shape[0] and 0 <= series_width <= z.shape[0]):
        raise ValueError("common_cells: the signs, n and series_width do not fit z")
    apply_map(matrix, w, z)
    for i in range(signs.shape[0]):
        if ((z[n + i] > 0.0) and relevant[i] != 0) != (signs[i] != 0):
            return False
    for i in range(series_width, z.shape[0]):
        if not z[i] > 0.0:
            return False
    return True


class CommonPeriod:
    """One pattern's period in the common case: each piece's map over all its cells
    (``maps``, stacked), its command (after the switch where ``new_command``), the pattern's
    checks unless ``checked`` is false (no friction); ``work`` and ``observed`` are the
    integrator's own arrays, which ``advance`` updates."""

    def __init__(self, maps, new_command, work, first, n, checked, relevant, signs,
                 series_width, observed):
        if not (maps.shape[0] == new_command.shape[0] > 0 and work.shape[0] == maps.shape[2]
                and 0 <= first and first + 2 <= work.shape[0] and 0 <= n <= work.shape[0]
                and relevant.shape[0] == signs.shape[0] and series_width <= maps.shape[1]
                and n + signs.shape[0] <= series_width
                and observed.shape[0] == series_width - n):
            raise ValueError("the period's maps, work vector, signs and observations do not"
                             " fit")
        self.maps, self.new_command, self.work, self.observed = maps, new_command, work, observed
        self.relevant, self.signs = relevant, signs
        self.first, self.n, self.checked, self.series_width = first, n, checked, series_width
        self.trial = np.empty(maps.shape[2])
        self.z = np.empty(maps.shape[1])

    @cython.locals(piece=cython.Py_ssize_t, i=cython.Py_ssize_t)
    def advance(self, before_1, before_2, after_1, after_2):
        """The period, all or nothing: True with ``work`` and ``observed`` at its end; False
        (nothing changed) if a piece leaves the pattern (an event, a kink, a clearance)."""
        trial, z = self.trial, self.z
        trial[:] = self.work
        for piece in range(self.maps.shape[0]):
            if self.new_command[piece]:
                trial[self.first], trial[self.first + 1] = after_1, after_2
            else:
                trial[self.first], trial[self.first + 1] = before_1, before_2
            if self.checked:
                if not common_cells(self.maps[piece], trial, self.n, self.relevant, self.signs,
                                    self.series_width, z):
                    return False
            else:
                apply_map(self.maps[piece], trial, z)
            trial[:self.n] = z[:self.n]
        self.work[:] = trial
        for i in range(self.series_width - self.n):
            self.observed[i] = z[self.n + i]
        return True


def _openblas_thread_setters() -> list:
    """``openblas_set_num_threads_local`` of the OpenBLAS copies numpy and scipy bundle (none if
    they are not found, e.g. another BLAS)."""
    setters = []
    for package in (np, scipy):
        folder = os.path.join(os.path.dirname(os.path.dirname(package.__file__)),
                              f"{package.__name__}.libs")
        for path in sorted(glob.glob(os.path.join(folder, "*openblas*.so*"))):
            try:
                setter = ctypes.CDLL(path).openblas_set_num_threads_local
            except (OSError, AttributeError):
                continue
            setter.restype, setter.argtypes = ctypes.c_int, [ctypes.c_int]
            setters.append(setter)
    return setters


_BLAS_THREAD_SETTERS = _openblas_thread_setters()


@contextlib.contextmanager
def single_blas_thread():
    """OpenBLAS on one thread (in this thread only) for the block.

    The matrices are small (tens of rows): BLAS threads gain nothing, but on a loaded machine
    they wait for a core, and one expm or Taylor-series product then takes milliseconds
    instead of tens of microseconds. Results do not depend on the thread count (OpenBLAS
    splits rows and columns, not sums).
    """
    previous = [setter(1) for setter in _BLAS_THREAD_SETTERS]
    try:
        yield
    finally:
        for setter, count in zip(_BLAS_THREAD_SETTERS, previous, strict=True):
            setter(count)


def _expm(matrix: np.ndarray) -> np.ndarray:
    """``scipy.linalg.expm`` on one BLAS thread."""
    with single_blas_thread():
        return scipy.linalg.expm(matrix)


@dataclass(frozen=True)
class LinearPlant:
    """The continuous-time linear part of a platform model and the structure of its friction.

    Notes
    -----
    ``x' = state x + force F + disturbance d + friction f``. Sliding friction on input k
    (of contact ``friction_contact[k]``) is ``f_k = -sgn(s_c) (friction_base_k +
    sum_l friction_load_gain[k, l] |load_l|)``, with ``s = sliding_velocity @ x`` and
    ``load = friction_load @ x + friction_load_offset``. A stuck contact c is held by friction
    input ``stick_input[c]`` up to ``breakaway_factor`` times that input's sliding capacity.
    ``output @ x`` is the measurement:
    positions then velocities in contract.STATE_JOINTS order, the scales unquantised.
    """

    state: np.ndarray  # (n, n)
    force: np.ndarray  # (n, 2): the two applied motor forces, N
    disturbance: np.ndarray  # (n, nd)
    friction: np.ndarray  # (n, nf)
    sliding_velocity: np.ndarray  # (ns, n)
    friction_load: np.ndarray  # (nl, n)
    friction_load_offset: np.ndarray  # (nl,)
    friction_contact: np.ndarray  # (nf,) int
    friction_base: np.ndarray  # (nf,)
    friction_load_gain: np.ndarray  # (nf, nl)
    stick_input: np.ndarray  # (ns,) int: the friction input that holds a stuck contact
    breakaway_factor: float  # static over sliding capacity
    output: np.ndarray  # (16, n)

    def sliding_friction(self, x: np.ndarray, direction: np.ndarray) -> np.ndarray:
        """Friction inputs (nf,) for the contacts' sliding directions (ns,), e.g. sgn(s)."""
        loads = np.abs(self.friction_load @ x + self.friction_load_offset)
        capacity = self.friction_base + self.friction_load_gain @ loads
        return -direction[self.friction_contact] * capacity


def current_loop_augmented(plant: LinearPlant, time_constant_s: float) -> tuple:
    """State matrix and command input of the plant with the two current-loop lag states.

    Notes
    -----
    ``X = [x, F]``, ``F' = (F_cmd - F) / tau``: ``A_aug = [[A, B_F], [0, -I/tau]]``,
    ``B_cmd = [0; I/tau]``. Returns (A_aug, B_cmd, B_disturbance, B_friction).
    """
    n = plant.state.shape[0]
    a = np.zeros((n + 2, n + 2))
    a[:n, :n] = plant.state
    a[:n, n:] = plant.force
    a[n:, n:] = -np.eye(2) / time_constant_s
    command = np.vstack([np.zeros((n, 2)), np.eye(2) / time_constant_s])
    disturbance = np.vstack([plant.disturbance, np.zeros((2, plant.disturbance.shape[1]))])
    friction = np.vstack([plant.friction, np.zeros((2, plant.friction.shape[1]))])
    return a, command, disturbance, friction


def period_pieces(period_s: float, substeps: int,
                  switch_s: float) -> list[tuple[float, bool, int]]:
    """(length, new command?, substep index) of the pieces a period is integrated in."""
    h = period_s / substeps
    pieces = []
    for j in range(substeps):
        start, end = j * h, (j + 1) * h
        if start < switch_s < end and not np.isclose(switch_s, end, rtol=0.0, atol=1e-15):
            pieces += [(switch_s - start, False, j), (end - switch_s, True, j)]
        else:
            pieces.append((h, end > switch_s + 1e-15, j))
    return pieces


GAUSS_LEGENDRE_3 = tuple(zip(*np.polynomial.legendre.leggauss(3), strict=True))


def kink_integrals(start: float, start_rate: float, end: float, end_rate: float,
                   duration_s: float) -> tuple[float, float, float] | None:
    """``I_m = int (c - t)^(m-1) / (m-1)! |load(t)| dt``, m = 1, 2, 3, over the part of the
    cell ``[0, c]`` in which the load has left the sign it starts with: after its crossing
    ``tau`` (a sign change), or between the two zeros of a dip through zero and back (the
    same sign at both ends). None if the load keeps its sign throughout.

    Notes
    -----
    The load over the cell is the cubic Hermite interpolant of its values and rates at both
    ends; a crossing by Newton from the linear estimate; a dip is the cubic's minimum below
    zero, its zeros by safeguarded Newton either side of it; the integrals by 3-point
    Gauss-Legendre quadrature on the part (exact for these degree-5 integrands).
    """
    c = duration_s
    a0, a1 = start, c * start_rate
    a2 = -3.0 * start - 2.0 * c * start_rate + 3.0 * end - c * end_rate
    a3 = 2.0 * start + c * start_rate - 2.0 * end + c * end_rate
    cubic = (a0, a1, a2, a3)
    if (start > 0.0) != (end > 0.0):
        low, high = start / (start - end), 1.0
        for _ in range(3):
            slope = (3.0 * a3 * low + 2.0 * a2) * low + a1
            if slope == 0.0:
                break
            low = min(1.0, max(0.0, low - (((a3 * low + a2) * low + a1) * low + a0) / slope))
        after = 1.0 if end > 0.0 else -1.0
    else:
        kept = 1.0 if start > 0.0 else -1.0  # the sign at both ends
        bottom = _cubic_minimum(tuple(kept * a for a in cubic))
        if bottom is None:
            return None
        low = _cubic_zero(cubic, 0.0, bottom)
        high = _cubic_zero(cubic, bottom, 1.0)
        after = -kept
    half, middle = 0.5 * (high - low), 0.5 * (high + low)
    sign_after = c * half if after > 0.0 else -c * half
    i1 = i2 = i3 = 0.0
    for node, weight in GAUSS_LEGENDRE_3:
        t = middle + half * node
        value = sign_after * weight * (((a3 * t + a2) * t + a1) * t + a0)
        rest = c * (1.0 - t)
        i1 += value
        i2 += value * rest
        i3 += value * rest * rest * 0.5
    return i1, i2, i3


def _cubic_minimum(cubic: tuple) -> float | None:
    """Where ``sum_k a_k s^k`` has its least value in (0, 1), if that value is below zero."""
    a0, a1, a2, a3 = cubic
    stationary = np.roots([3.0 * a3, 2.0 * a2, a1]) if (a3 or a2) else np.zeros(0)
    inside = [float(s.real) for s in stationary
              if abs(s.imag) <= 1e-12 * max(1.0, abs(s.real)) and 0.0 < s.real < 1.0]
    lowest = min(inside, default=None, key=lambda s: ((a3 * s + a2) * s + a1) * s + a0)
    if lowest is None or not ((a3 * lowest + a2) * lowest + a1) * lowest + a0 < 0.0:
        return None
    return lowest


def _cubic_zero(cubic: tuple, low: float, high: float) -> float:
    """The zero of ``sum_k a_k s^k`` in ``[low, high]``, where it changes sign, to rounding
    (Newton, bisecting where a step would leave the bracket)."""
    a0, a1, a2, a3 = cubic

    def value(s: float) -> float:
        return ((a3 * s + a2) * s + a1) * s + a0

    rising = value(high) > value(low)
    s = 0.5 * (low + high)
    for _ in range(60):
        f = value(s)
        if f == 0.0:
            return s
        if (f > 0.0) == rising:
            high = s
        else:
            low = s
        slope = (3.0 * a3 * s + 2.0 * a2) * s + a1
        newton = s - f / slope if slope != 0.0 else low - 1.0
        s = newton if low < newton < high else 0.5 * (low + high)
        if high - low <= 1e-15:
            break
    return s


MAX_EVENTS_PER_CELL = 64
"""A cell with more friction events than this is a pattern that does not settle (a bug)."""

TAYLOR_REMAINDER = 1e-18
"""The event cells' Taylor series stop where ``(rho t)^K / K!``, rho the pattern's spectral
radius, t the cell, falls below this: far below the rounding of the sums."""


NEGLIGIBLE_TERM = 1e-13
"""A signal's Taylor term this much below its largest one over the span is rounding."""

ROOT_SAMPLES = 8
"""Points at which an event's signal is sampled over its span to bracket its first zero."""

ROUNDING = 1e-12
"""A Taylor coefficient within this fraction of the sum of its terms' magnitudes is rounding
(with a margin over float64's 1e-16 for the sums that brought the state there)."""


def taylor_terms(spectral_radius_times_span: float) -> int:
    """The number of terms K + 1 of an exponential's series whose remainder is negligible."""
    x, term, k = spectral_radius_times_span, 1.0, 0
    while term > TAYLOR_REMAINDER or k < 4:
        k += 1
        term *= x / k
    return k + 1


def first_root(coefficients: list, sign: float, span: float, horizon: float,
               rounding: list | None = None) -> float | None:
    """The time in ``[0, span]`` at which ``sign g``, ``g(t) = sum_k c_k t^k``, leaves > 0.

    Leading terms within their ``rounding`` (per coefficient) or below ``NEGLIGIBLE_TERM`` of
    the largest (``c_k horizon^k``, horizon the pattern's time scale) are rounding (a signal
    that an event just brought to zero, its rate at a breakaway) and are divided out: the sign
    just after 0 is that of the first term that counts. 0 if that sign
    is wrong (the pattern is broken at the start); None if ``sign g > 0`` just after 0 and at
    ``span``; else safeguarded Newton on the bracket, to rounding.
    """
    sizes = [abs(c) * horizon ** k for k, c in enumerate(coefficients)]
    largest = max(sizes)
    if not largest > 0.0:  # zero throughout, or not finite (the machine faults on the state)
        return None
    relative = NEGLIGIBLE_TERM * largest
    rounding = rounding or [0.0] * len(sizes)
    first = next((k for k, (size, r) in enumerate(zip(sizes, rounding, strict=True))
                  if size > relative and abs(coefficients[k]) > r), None)
    if first is None:
        return None
    last = max(k for k, size in enumerate(sizes) if size > TAYLOR_REMAINDER * largest)
    coefficients = coefficients[first:last + 1]  # the tail is below rounding

    def value_and_slope(t: float) -> tuple[float, float]:
        value = slope = 0.0
        for c in reversed(coefficients):
            slope = slope * t + value
            value = value * t + c
        return sign * value, sign * slope

    at_low = value_and_slope(0.0)[0]
    if at_low < 0.0:
        return 0.0
    low = high = 0.0
    for i in range(1, ROOT_SAMPLES + 1):  # the first sample past a sign change
        low, high = high, span * i / ROOT_SAMPLES
        at_high = value_and_slope(high)[0]
        if at_high <= 0.0:
            break
        at_low = at_high
    else:
        return None
    t = low + at_low / (at_low - at_high) * (high - low)
    for _ in range(100):
        value, slope = value_and_slope(t)
        if value > 0.0:
            low = t
        else:
            high = t
            if value == 0.0:
                break
        step = value / slope if slope != 0.0 else math.inf
        if abs(step) <= 1e-16 * span:
            break
        newton = t - step
        t = newton if low < newton < high else 0.5 * (low + high)
        if high - low <= 4e-16 * span:
            break
    return t


def polynomial(coefficients: list, t: float) -> float:
    """``sum_k c_k t^k`` (Horner)."""
    value = 0.0
    for c in reversed(coefficients):
        value = value * t + c
    return value


def dip_root(coefficients: list, sign: float, span: float, horizon: float,
             rounding: list | None = None) -> float | None:
    """Where ``sign g`` reaches zero in a dip inside ``[0, span]`` though positive at both ends
    (a sliding velocity that touches zero: a stop), else None; g as in ``first_root``."""
    slope = [k * c for k, c in enumerate(coefficients)][1:]
    if not (sign * slope[0] < 0.0 and sign * polynomial(slope, span) > 0.0):
        return None
    bottom = first_root(slope, -sign, span, horizon)
    if bottom is None or sign * polynomial(coefficients, bottom) > 0.0:
        return None
    return first_root(coefficients, sign, bottom, horizon, rounding)


GUARD_REACH = 2.0
"""A signal (sliding velocity, load, stick slack) that dips through zero and back within a
cell must be followed through the cell: a contact signal through its events, a load by the
kink correction of its dip. With a rate monotone over the cell it can only
if it heads for zero at the cell's start and leaves it at the end, and both ends are within the
rate times the cell of zero (their reach); this is twice that, a margin for rates that are not
monotone. The maps give, at each cell boundary, ``value -+ reach rate`` (the clearances on
arriving and on leaving)."""


@dataclass
class Pattern:
    """One friction pattern: its dynamics, and its maps and time series once needed.

    ``generator``: ``X' = generator w``; ``observation``: ``observed = observation w``;
    ``jump``: the friction change per unit |load| when a load changes sign; ``stuck``,
    ``signs``: the pattern. Built at first use: ``maps[length][k - 1]``, the map over k cells
    of that piece length, to ``[X, observed]`` and the clearances of the pattern's signals
    (``guarded``: the sliding velocities, loads and stick slacks that matter to it) at the
    cell boundaries 0..k (``GUARD_REACH``);
    ``kink[:, 3 l:3 l + 3]``, the state and observation change per unit ``I_1, I_2, I_3``
    when load l changes sign; ``series``: ``[X(t), observed(t)] = sum_k t^k (series w)[k]``,
    the map's Taylor coefficients, accurate for t up to 1 / ``radius`` (at least the spectral
    radius of the pattern's state matrix).
    """

    generator: np.ndarray
    observation: np.ndarray
    jump: np.ndarray
    stuck: np.ndarray
    signs: np.ndarray
    maps: list[list[np.ndarray]] | None = None
    kink: np.ndarray | None = None
    series: np.ndarray | None = None
    series_magnitude: np.ndarray | None = None  # |series|: the coefficients' rounding
    radius: float = 0.0
    period_maps: np.ndarray | None = None  # the map over all cells of each piece, stacked
    guarded: np.ndarray | None = None  # the signals (observed indices) of the clearance rows


class PiecewiseExactIntegrator:
    """Steps ``X = [x, F]`` (plant state and applied motor forces) over one control period.

    Notes
    -----
    The work vector is ``w = [X, F_cmd, d, 1]``; every map takes it to ``[X, observed]`` at
    the end of its duration, ``observed = [sliding velocities (ns), loads (nl), stick slacks
    (2 ns), load rates (nl)]``; the 1 carries the load offsets and the constant part of the
    friction.

    A pattern is the set of stuck contacts, the sliding directions of the others and the signs
    of the loads that feed a friction. Sliding friction is the affine feedback
    ``f = -sgn(s) (F0 + D S_l (C_l X + o))``; a stuck contact c is the
    constraint ``s_c = C_c X = 0``, held by the force ``f_S = -(C_S B_S)^-1 C_S X'`` through
    its ``stick_input``, so ``X' = (I - B_S (C_S B_S)^-1 C_S)(A X + ...)``: linear too. Its
    slacks, ``breakaway_factor (F0 + D S_l (C_l X + o)) -+ f_c``, are linear in the pattern
    as well. A map is valid while all the pattern's signs hold at its end and the slacks are
    positive.

    A load l of a sliding contact that changes sign at tau inside a cell leaves the friction
    short by ``Delta_l |load_l(t)|`` after tau (``Delta_l = -2 sgn(s) D_l`` through B_f,
    projected on the constraints); the cell's end is corrected by
    ``int_tau^c e^{A (c - t)} Delta_l |load_l(t)| dt ~ sum_m A^(m-1) Delta_l I_m``
    (``kink_integrals``), an error of order ``(omega c)^3`` of the kink's effect; a load that
    dips through zero and back between tau_1 and tau_2 in one cell likewise, with the integral
    over ``[tau_1, tau_2]``.
    """

    def __init__(self, plant: LinearPlant, time_constant_s: float, period_s: float, substeps: int,
                 switch_s: float, cells: int = 8):
        if substeps < 1:
            raise ValueError(f"substeps: must be >= 1, got {substeps}")
        if cells < 1:
            raise ValueError(f"cells: must be >= 1, got {cells}")
        if not 0.0 <= switch_s <= period_s:
            raise ValueError(f"switch_s: the command switch must lie in the period [0,"
                             f" {period_s} s], got {switch_s}")
        self.plant, self.substeps, self.cells = plant, substeps, cells
        a, b_cmd, b_d, b_f = current_loop_augmented(plant, time_constant_s)
        self._a, self._b_friction = a, b_f
        self.n_states = n = a.shape[0]
        n_d = b_d.shape[1]
        self._inputs = np.hstack([b_cmd, b_d, np.zeros((n, 1))])
        self._command = slice(n, n + 2)
        self._disturbance = slice(n + 2, n + 2 + n_d)
        self.n_work = n + 3 + n_d
        self.n_sliding = ns = plant.sliding_velocity.shape[0]
        self.n_loads = nl = plant.friction_load.shape[0]
        self.n_signed = ns + nl + 2 * ns
        self._sliding_rows = np.hstack([plant.sliding_velocity, np.zeros((ns, 2))])
        self._load_rows = np.hstack([plant.friction_load, np.zeros((nl, 2))])
        self._rates = slice(n + self.n_signed, n + self.n_signed + nl)
        self._series_width = n + self.n_signed + nl  # [X, observed]
        self.friction_active = bool(np.any(plant.friction_base)
                                    or np.any(plant.friction_load_gain))
        self._stuck_sets = {}  # per stuck set: the key prefix and the signs that matter
        for code in range(2 ** ns):
            stuck = np.array([bool(code >> c & 1) for c in range(ns)])
            sliding_inputs = ~stuck[plant.friction_contact]
            kink_loads = np.any(plant.friction_load_gain[sliding_inputs] != 0.0, axis=0)
            capacity_loads = np.any(plant.friction_load_gain[plant.stick_input[stuck]] != 0.0,
                                    axis=0)
            relevant = np.concatenate([~stuck, kink_loads | capacity_loads, stuck, stuck])
            slack_positive = np.concatenate([np.zeros(ns + nl, dtype=bool), stuck, stuck])
            self._stuck_sets[tuple(stuck.tolist())] = (stuck, stuck.tobytes(), relevant,
                                                        slack_positive, kink_loads)
        self.pieces = period_pieces(period_s, substeps, switch_s)
        self.lengths = sorted({round(length, 15) for length, _, _ in self.pieces})
        self._piece_length_index = [self.lengths.index(round(length, 15))
                                    for length, _, _ in self.pieces]
        self._cell_s = [length / cells for length in self.lengths]
        self._radius = 1.0 / period_s  # the least time scale of the patterns' series
        # Friction-free maps over k cells of each piece length, k = 1..cells.
        free = self._observation(a, self._inputs)
        self._free = [self._maps(a, self._inputs, free, cell, cells) for cell in self._cell_s]
        self._patterns: dict[bytes, Pattern] = {}
        self._new_command = np.array([new for _, new, _ in self.pieces])
        self._free_period = self._period_maps(self._free)
        self.output = np.hstack([plant.output, np.zeros((plant.output.shape[0], 2))])
        self.work = np.zeros(self.n_work)
        self._observed = np.zeros(self._series_width - n)
        self._no_signs = np.zeros(0, dtype=bool)  # a friction-free plant's pattern
        self._common, self._common_for = None, None  # common_period()'s, and its pattern
        self.reset(np.zeros(n))

    def _observation(self, a: np.ndarray, inputs: np.ndarray,
                     stick: np.ndarray | None = None) -> np.ndarray:
        """Rows of ``observed`` as functions of ``[X, w[n:]]`` for ``X' = a X + inputs w[n:]``;
        ``stick``: the (2 ns) rows of the stick slacks (zero if None)."""
        ns, nl, n = self.n_sliding, self.n_loads, self.n_states
        zeros_in = np.zeros((ns + nl, inputs.shape[1]))
        observed = np.vstack([
            np.hstack([np.vstack([self._sliding_rows, self._load_rows]), zeros_in]),
            stick if stick is not None else np.zeros((2 * ns, n + inputs.shape[1])),
            self._load_rows @ np.hstack([a, inputs])])
        observed[ns:ns + nl, -1] += self.plant.friction_load_offset
        return observed

    def _zoh_with(self, a: np.ndarray, b: np.ndarray, duration_s: float) -> np.ndarray:
        """``Gamma(t) = int_0^t e^{A s} ds B``."""
        n, m = a.shape[0], b.shape[1]
        block = np.zeros((n + m, n + m))
        block[:n, :n], block[:n, n:] = a, b
        return _expm(block * duration_s)[:n, n:]

    def _maps(self, a: np.ndarray, inputs: np.ndarray, observation: np.ndarray,
              duration_s: float, count: int = 1) -> list[np.ndarray]:
        """Maps of w over ``k duration_s``, k = 1..count, for ``X' = a X + inputs w[n:]``.

        Built from one expm by ``Phi_(k+1) = Phi_1 Phi_k``, ``Gamma_(k+1) = Phi_1 Gamma_k +
        Gamma_1``; each is ``[step; observation [step; 0 I]]``.
        """
        n, m = self.n_states, inputs.shape[1]
        block = np.zeros((n + m, n + m))
        block[:n, :n], block[:n, n:] = a, inputs
        one_step = _expm(block * duration_s)[:n, :]
        step = one_step.copy()
        maps = []
        for _ in range(count):
            observed = observation[:, :n] @ step
            observed[:, n:] += observation[:, n:]
            maps.append(np.vstack([step, observed]))
            step = one_step[:, :n] @ step
            step[:, n:] += one_step[:, n:]
        return maps

    def _period_maps(self, maps: list[list[np.ndarray]]) -> np.ndarray:
        """Each piece's map over all its cells, stacked in the period's order."""
        return np.stack([maps[index][self.cells - 1] for index in self._piece_length_index])

    def _apply(self, matrix: np.ndarray) -> np.ndarray:
        """``matrix @ self.work`` by ``apply_map``."""
        out = np.empty(matrix.shape[0])
        apply_map(matrix, self.work, out)
        return out

    def _pattern(self, key: bytes, stuck: np.ndarray, signs: np.ndarray) -> Pattern:
        """The maps of one pattern, cached; signs: ``observed[:n_signed] > 0``."""
        pattern = self._patterns.get(key)
        if pattern is None:
            p, n, ns, nl = self.plant, self.n_states, self.n_sliding, self.n_loads
            plus_minus = np.where(signs, 1.0, -1.0)
            load_sign = plus_minus[ns:ns + nl]
            sliding_inputs = ~stuck[p.friction_contact]
            direction = plus_minus[:ns][p.friction_contact] * sliding_inputs
            gain = -direction[:, None] * p.friction_load_gain * load_sign
            feedback = np.hstack([gain @ p.friction_load, np.zeros((gain.shape[0], 2))])
            a = self._a + self._b_friction @ feedback
            inputs = self._inputs.copy()
            inputs[:, -1] = self._b_friction @ (-direction * p.friction_base
                                                + gain @ p.friction_load_offset)
            jump = self._b_friction @ (-2.0 * direction[:, None] * p.friction_load_gain)
            stick = np.zeros((2 * ns, n + inputs.shape[1]))
            if stuck.any():
                through = self._b_friction[:, p.stick_input[stuck]]
                constrained = self._sliding_rows[stuck]
                solve = np.linalg.inv(constrained @ through)
                forces = -solve @ constrained @ np.hstack([a, inputs])
                projection = np.eye(n) - through @ solve @ constrained
                a, inputs, jump = projection @ a, projection @ inputs, projection @ jump
                capacity_gain = (p.breakaway_factor * p.friction_load_gain[p.stick_input[stuck]]
                                 * load_sign)
                capacity = np.hstack([capacity_gain @ self._load_rows,
                                      np.zeros((forces.shape[0], inputs.shape[1]))])
                capacity[:, -1] = (p.breakaway_factor * p.friction_base[p.stick_input[stuck]]
                                   + capacity_gain @ p.friction_load_offset)
                stick[:ns][stuck] = capacity - forces
                stick[ns:][stuck] = capacity + forces
            observation = self._observation(a, inputs, stick)
            pattern = self._patterns[key] = Pattern(np.hstack([a, inputs]), observation, jump,
                                                    stuck, signs)
        return pattern

    def _mapped(self, pattern: Pattern) -> Pattern:
        """``pattern`` with its maps and kink corrections, built at their first use (patterns
        met only within event cells never need them)."""
        if pattern.maps is None:
            n, generator, observation = self.n_states, pattern.generator, pattern.observation
            a, inputs = generator[:, :n], generator[:, n:]
            maps = [self._maps(a, inputs, observation, cell, self.cells)
                    for cell in self._cell_s]
            pattern.kink = np.hstack([np.vstack([columns, observation[:, :n] @ columns])
                                      for columns in (np.column_stack([d, a @ d, a @ a @ d])
                                                      for d in pattern.jump.T)])
            # Clearances of the pattern's signals at each cell boundary (see ``GUARD_REACH``).
            signals = self._stuck_sets[tuple(pattern.stuck.tolist())][2].nonzero()[0]
            pattern.guarded = signals
            guards = observation[signals] * np.where(pattern.signs[signals], 1.0, -1.0)[:, None]
            rates = guards[:, :n] @ generator
            held = guards.copy()
            held[:, :n] = 0.0
            pattern.maps = []
            for cell, length_maps in zip(self._cell_s, maps, strict=True):
                reach = GUARD_REACH * cell
                clearances = [np.vstack([guards - reach * rates, guards + reach * rates])]
                for m in length_maps:
                    value, rate = guards[:, :n] @ m[:n] + held, rates[:, :n] @ m[:n]
                    clearances.append(np.vstack([value - reach * rate, value + reach * rate]))
                pattern.maps.append([np.vstack([m] + clearances[:k + 2])
                                     for k, m in enumerate(length_maps)])
            pattern.period_maps = self._period_maps(pattern.maps)
        return pattern

    @property
    def state(self) -> np.ndarray:
        """``X = [x, F]`` (a view: writing to it changes the integrator's state)."""
        return self.work[:self.n_states]

    def reset(self, state: np.ndarray, stuck: list[bool] | None = None) -> None:
        """Set X; contacts at rest start stuck (static friction holds them), unless ``stuck``
        says which are (to carry an integrator's state over to a rebuilt one)."""
        n = self.n_states
        self.work[:] = 0.0
        self.work[-1] = 1.0
        self.work[:n] = state
        self._observed[:] = self._apply(self._observation(self._a, self._inputs))
        self._set_stuck(list(stuck) if stuck is not None else
                        [s == 0.0 for s in self._observed[:self.n_sliding].tolist()])

    def advance(self, before_switch: np.ndarray, after_switch: np.ndarray,
                disturbance_per_substep: np.ndarray | None) -> None:
        """One control period, piece by piece through whatever events it holds: the commands
        (2,) acting before and from ``switch_s``, disturbances (substeps, nd) or None."""
        w, first = self.work, self._command.start
        for (_, new_command, j), length_index in zip(self.pieces, self._piece_length_index,
                                                     strict=True):
            w[first], w[first + 1] = after_switch if new_command else before_switch
            if disturbance_per_substep is not None:
                w[self._disturbance] = disturbance_per_substep[j]
            self._advance_piece(length_index)

    def common_period(self) -> CommonPeriod | None:
        """The current pattern's ``CommonPeriod`` (built once per pattern met); None where it
        does not apply (the pattern is to be found from the state first)."""
        if not self.friction_active:
            maps, relevant, signs = self._free_period, self._no_signs, self._no_signs
        elif self._current is None:
            return None
        else:
            maps, relevant, signs = (self._current[2].period_maps, self._stuck_set[2],
                                     self._current[1])
        if self._common is None or self._common_for[0] is not maps \
                or self._common_for[1] is not signs:
            self._common = CommonPeriod(maps, self._new_command, self.work, self._command.start,
                                        self.n_states, self.friction_active, relevant, signs,
                                        self._series_width, self._observed)
            self._common_for = maps, signs
        return self._common

    def _commit(self, z: np.ndarray) -> None:
        n = self.n_states
        self.work[:n], self._observed[:] = z[:n], z[n:self._series_width]

    def _advance_piece(self, length_index: int) -> None:
        remaining = self.cells
        if not self.friction_active:
            self._commit(self._apply(self._free[length_index][remaining - 1]))
            return
        while remaining > 0:
            remaining -= self._advance_exact(length_index, remaining)

    def _advance_exact(self, length_index: int, remaining: int) -> int:
        """Advance up to ``remaining`` cells with the exact maps; the cells taken.

        Steps to the end, or to the last cell boundary before the first change of pattern
        (located by linear interpolation, then halving), or through the next cell
        (``_advance_cell``).
        The current pattern is kept while its maps hold (the common case: one matvec).
        """
        w, n, n_signed = self.work, self.n_states, self.n_signed
        stuck, prefix, relevant, slack_positive, _ = self._stuck_set
        if self._current is None:
            signs = (self._observed[:n_signed] > 0.0) & relevant | slack_positive  # slack > 0
            body = signs.tobytes()
            self._current = body, signs, self._mapped(self._pattern(prefix + body, stuck, signs))
        body, signs, pattern = self._current
        maps = pattern.maps[length_index]
        z = np.empty(maps[remaining - 1].shape[0])
        if common_cells(maps[remaining - 1], w, n, relevant, signs, self._series_width, z):
            self._commit(z)
            return remaining
        end_signs = (z[n:n + n_signed] > 0.0) & relevant
        if end_signs.tobytes() == body:
            return self._commit_checked(length_index, remaining, z)
        self._current = None
        changed = (end_signs != signs).nonzero()[0]  # np.flatnonzero, without its wrappers
        start, end = self._observed[changed], z[n + changed]
        crossing = start * end < 0.0  # else the start value is stale (just after an event)
        fraction = np.where(crossing, start / np.where(crossing, start - end, 1.0), 0.0)
        taken = int(float(np.minimum.reduce(fraction)) * remaining)  # np.min
        while taken > 0:
            z = self._apply(maps[taken - 1])
            if ((z[n:n + n_signed] > 0.0) & relevant).tobytes() == body:
                self._current = body, signs, pattern
                return self._commit_checked(length_index, taken, z)
            taken //= 2
        self._current = body, signs, pattern
        return self._advance_cell(length_index)

    def _commit_checked(self, length_index: int, cells: int, z: np.ndarray) -> int:
        """Commit ``z``, the end of ``cells`` cells of the current pattern with the clearances
        at their boundaries (a map's last rows), unless a signal may dip through zero within a
        cell (``GUARD_REACH``) or is below zero at a boundary: then step to that cell, and
        through it (``_advance_cell``). The cells taken."""
        clearances = z[self._series_width:]
        if float(np.minimum.reduce(clearances)) > 0.0:  # np.min: the common case
            self._commit(z)
            return cells
        unsafe = self._unsafe(clearances, cells).any(axis=1).nonzero()[0]
        if not unsafe.size:
            self._commit(z)
            return cells
        first = int(unsafe[0])
        if first:
            self._commit(self._apply(self._current[2].maps[length_index][first - 1]))
            return first
        return self._advance_cell(length_index)

    @staticmethod
    def _unsafe(clearances: np.ndarray, cells: int) -> np.ndarray:
        """(cells, signals): whether each signal may dip through zero within each cell, or is
        below zero at its end (the clearances at the cells' boundaries, ``GUARD_REACH``)."""
        arriving, leaving = clearances.reshape(cells + 1, 2, -1).transpose(1, 0, 2)
        return (((leaving[:-1] < 0.0) & (arriving[1:] < 0.0))
                | (arriving[1:] + leaving[1:] < 0.0))

    def _advance_cell(self, length_index: int) -> int:
        """One cell of the current pattern: through its events if a contact signal changes
        sign in it or may dip through zero (``GUARD_REACH``); else by its map, with the kink
        correction of each friction load that changes sign in it or dips through zero and
        back. 1, the cells taken."""
        n, ns, nl, n_signed = self.n_states, self.n_sliding, self.n_loads, self.n_signed
        relevant, kink_loads = self._stuck_set[2], self._stuck_set[4]
        body, signs, pattern = self._current
        z = self._apply(pattern.maps[length_index][0])
        change = ((z[n:n + n_signed] > 0.0) & relevant) != signs
        loads = np.zeros(n_signed, dtype=bool)
        loads[ns:ns + nl] = True
        unsafe = np.zeros(n_signed, dtype=bool)
        unsafe[pattern.guarded] = self._unsafe(z[self._series_width:], 1)[0]
        if ((change | unsafe) & ~loads).any():
            self._advance_events(self._cell_s[length_index])
            return 1
        kinked = ((change | unsafe)[ns:ns + nl] & kink_loads).nonzero()[0]
        if kinked.size:
            z = z.copy()
            z[:self._series_width] += self._kink_correction(pattern, kinked, z, length_index)
        self._commit(z)
        if change.any():  # the loads' new signs: a new pattern
            self._current = None
        return 1

    def _kink_correction(self, pattern: Pattern, loads: np.ndarray, z: np.ndarray,
                         length_index: int) -> np.ndarray:
        """The correction of one cell's end for the loads that left their sign within it
        (``kink_integrals``; a load that turns out to keep it adds nothing)."""
        ns, rate = self.n_sliding, self._rates.start - self.n_states
        start, end = self._observed, z[self.n_states:self._series_width]
        cell = self._cell_s[length_index]
        integrals = []
        for load in loads.tolist():
            integrals += kink_integrals(float(start[ns + load]), float(start[rate + load]),
                                        float(end[ns + load]), float(end[rate + load]),
                                        cell) or (0.0, 0.0, 0.0)
        columns = (3 * loads[:, None] + np.arange(3)).ravel()
        return pattern.kink[:, columns] @ np.array(integrals)

    def _advance_events(self, span: float) -> None:
        """One cell of length ``span`` through its stops, reversals, breakaways and load
        kinks, each at the first root of its signal's Taylor series (module notes), taken
        over chunks of at most 1 / (the pattern's spectral radius)."""
        with single_blas_thread():  # the series' products are large enough to be threaded
            self._follow_events(span)

    def _follow_events(self, span: float) -> None:
        n, n_signed = self.n_states, self.n_signed
        events = 0
        while span > 0.0:
            relevant = self._stuck_set[2]
            _, signs, pattern = self._current
            series = self._series(pattern)
            horizon = min(self._cell_s[-1], 1.0 / pattern.radius)
            chunk = min(span, horizon)
            coefficients = (series @ self.work).reshape(-1, self._series_width)
            exponents = np.arange(coefficients.shape[0])
            end = chunk ** exponents @ coefficients
            start_signs = (coefficients[0, n:n + n_signed] > 0.0) & relevant
            end_signs = (end[n:n + n_signed] > 0.0) & relevant
            changed = (start_signs != signs) | (end_signs != signs)
            # Each coefficient's rounding: that of the sum of its terms' magnitudes.
            rounding = ROUNDING * (pattern.series_magnitude @ np.abs(self.work)).reshape(
                -1, self._series_width)
            found = []
            for signal in (changed | relevant).nonzero()[0].tolist():
                root = first_root if changed[signal] else dip_root
                at = root(coefficients[:, n + signal].tolist(), 1.0 if signs[signal] else -1.0,
                          chunk, horizon, rounding[:, n + signal].tolist())
                if at is not None:
                    found.append((at, signal))
            if not found:
                self._commit(end)
                span -= chunk
                continue
            at, signal = min(found)
            self._commit(at ** exponents @ coefficients)
            self._switch(signal)
            span -= at
            events += 1
            if events > MAX_EVENTS_PER_CELL:
                raise RuntimeError(f"friction: more than {MAX_EVENTS_PER_CELL} stick/slip"
                                   " events in one cell; the pattern does not settle")

    def _series(self, pattern: Pattern) -> np.ndarray:
        """``pattern.series``, built at its first use."""
        if pattern.series is None:
            n = self.n_states
            generator, observation = pattern.generator, pattern.observation
            a = generator[:, :n]
            pattern.radius = max(float(np.max(np.abs(np.linalg.eigvals(a)))), self._radius)
            blocks = [np.vstack([np.eye(n, generator.shape[1]), observation])]
            power, factorial = generator, 1.0
            for k in range(1, taylor_terms(min(pattern.radius * max(self._cell_s), 1.0))):
                factorial *= k
                blocks.append(np.vstack([power, observation[:, :n] @ power]) / factorial)
                power = a @ power
            pattern.series = np.vstack(blocks)
            pattern.series_magnitude = np.abs(pattern.series)
        return pattern.series

    def _switch(self, event: int) -> None:
        """Enter the pattern after ``event`` (an index of ``observed``, at zero now).

        A stopping contact sticks if the static capacity holds it, else slides the other way;
        a contact whose stick slack reaches zero breaks away, sliding the way its holding
        force gave up; so does then any stuck contact the new pattern overloads (the most
        overloaded first).
        """
        ns, nl = self.n_sliding, self.n_loads
        _, signs, _ = self._current
        relevant = self._stuck_set[2]
        positive = np.where(relevant[:ns + nl], signs[:ns + nl],
                            self._observed[:ns + nl] > 0.0).tolist()
        stuck = list(self.stuck)
        if event < ns:
            stuck[event] = True
            self._come_to_rest(event)
        elif event < ns + nl:
            positive[event] = not positive[event]
        else:
            contact = (event - ns - nl) % ns
            stuck[contact] = False
            positive[contact] = event >= ns + nl + ns  # capacity + force < 0: slides forward
        for _ in range(ns + 1):
            stuck_array, prefix, relevant, slack_positive, _ = self._stuck_sets[tuple(stuck)]
            new_signs = np.array(positive + [False] * (2 * ns)) & relevant | slack_positive
            body = new_signs.tobytes()
            pattern = self._pattern(prefix + body, stuck_array, new_signs)
            observed = self._apply(pattern.observation)
            slacks = observed[ns + nl:ns + nl + 2 * ns].tolist()
            overloaded = min((slacks[i], i) for i in range(2 * ns) if stuck[i % ns]) \
                if any(stuck) else (0.0, 0)
            if overloaded[0] >= 0.0:
                break
            stuck[overloaded[1] % ns] = False
            positive[overloaded[1] % ns] = overloaded[1] >= ns
        self.stuck, self._stuck_set = stuck, self._stuck_sets[tuple(stuck)]
        self._current, self._observed[:] = (body, new_signs, self._mapped(pattern)), observed

    def _come_to_rest(self, contact: int) -> None:
        """A contact that stops is at rest exactly: the located root leaves its sliding velocity
        at rounding size (about 1e-22 m/s), which the stuck pattern's map would carry on as a
        velocity beside a position that no longer moves. The least change of the state that
        makes it zero is taken out (exact where the velocity is a state of its own)."""
        row = self.plant.sliding_velocity[contact]
        x = self.work[:len(row)]  # a view: the plant's states and its held inputs
        x -= row * ((row @ x) / (row @ row))

    def _set_stuck(self, stuck: list) -> None:
        self.stuck = stuck
        self._stuck_set = self._stuck_sets[tuple(stuck)]
        self._current = None
