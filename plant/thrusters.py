"""A vehicle's thrusters: allocation, thrust curve, driver quantisation, limits and lag, from its data file.

The commanded body-frame force tau is allocated to n thruster forces f = B^+ tau, where column i of
the 6 x n matrix B is [e_i; r_i x e_i] for thruster i pushing along e_i at r_i, and B^+ = B^T (B B^T)^-1
is its pseudo-inverse (the least-squares thrusts; B^-1 when n = 6). Each force then meets what the
hardware does to it: a dead band (no thrust below it), the driver's command in ``levels`` steps per
direction, the thrust curve of that normalised command (an odd polynomial, scaled to the forward and
reverse limits), and a lag between command and thrust: a first-order lag of time constant ``tau``,
in series, for a thruster that has one, with a zero and a second-order pair (``lag_zero``,
``lag_wn``, ``lag_zeta``). Over a communication step the command is held; the lag is integrated
exactly (its state-space form's matrix exponential) and each RK4 sub-step gets the mean thrust over
it. Standard library only.

The state and the per-step arithmetic (allocation, driver, faults, lag, mean forces) are arrays of doubles
and the functions over them below, written in the subset of Python that plant/ccode.py translates to C:
the plant's advance (plant/auv.py) calls them once per sub-step, compiled or interpreted, the same text.

Faults: thruster i delivers ``efficiency[i]`` times its thrust (1 healthy, 0.5 half, 0 dead) from
``t_fault[i]`` on (checked at each RK4 sub-step's start), or, stuck, the thrust ``stuck[i]`` whatever it
is told (a jammed driver or a fouled propeller turning at one speed). The allocation does not know: it is what a
controller that believes every thruster healthy gets. What the faults cost is reported, not hidden:
``rank`` is the rank of the allocation matrix with the faults applied (below 6, a DOF is lost: no
thrusts can produce some body forces), ``saturated`` the number of thrusters told to exceed their limit.
"""

from __future__ import annotations

import math
from array import array
from dataclasses import dataclass

from .inertia import cholesky_failure, inverse

MAX_THRUSTERS = 8  # the plant FMU's rows: enough for the BlueROV2 Heavy
MAX_ORDER = 3  # the lag's order: a first-order lag in series with a second-order pair
EPS = 1e-9  # s: a fault time is reached within it (communication times are sums of floats)

# The parameter array (offsets): counts and limits; B^+ (row i of thruster i at BINV + 6 i); B (row r at
# BODY + MAX_THRUSTERS r); the faults; the lag's discrete step over h (Ad row-major, bd), the mean output over
# it (c_mean, d_mean) and its output c; the driver's table of level thrusts, last.
COUNT, ORDER, TOP, DEADBAND, FORWARD, REVERSE, BINV = 0, 1, 2, 3, 4, 5, 6
BODY = BINV + 6 * MAX_THRUSTERS
EFFICIENCY = BODY + 6 * MAX_THRUSTERS
T_FAULT = EFFICIENCY + MAX_THRUSTERS
STUCK = T_FAULT + MAX_THRUSTERS  # 1: stuck from t_fault on
STUCK_AT = STUCK + MAX_THRUSTERS
AD = STUCK_AT + MAX_THRUSTERS
BD = AD + MAX_ORDER * MAX_ORDER
C_MEAN = BD + MAX_ORDER
D_MEAN = C_MEAN + MAX_ORDER
C_LAG = D_MEAN + 1
TABLE = C_LAG + MAX_ORDER
# The state array: each thruster's lag state (thruster i at LAG + MAX_ORDER i), its gain and offset now, its
# thrust, and the number of thrusters last told more than they give.
LAG = 0
GAIN = LAG + MAX_ORDER * MAX_THRUSTERS
OFFSET = GAIN + MAX_THRUSTERS
THRUST = OFFSET + MAX_THRUSTERS
SATURATED = THRUST + MAX_THRUSTERS
STATE_SIZE = SATURATED + 1


@dataclass(frozen=True)
class Thrusters:
    positions: tuple  # n (x, y, z) in the body frame, m
    directions: tuple  # n unit vectors
    forward: float = 21.6  # N, thrust at the full forward command
    reverse: float = 14.0  # N, at the full reverse command
    deadband: float = 0.4  # N
    tau: float = 0.1  # s
    levels: int = 127
    curve: tuple = (1.0, 0.0, 0.0, 0.0, 0.0)  # c1, c3, c5, c7, c9: thrust ~ c1 u + c3 u^3 + ... + c9 u^9
    lag_zero: float = 0.0  # s: a zero (T s + 1) in the lag's numerator (0: none)
    lag_wn: float = 0.0  # rad/s: a second-order pair 1 / (s^2 / wn^2 + 2 zeta s / wn + 1) (0: none)
    lag_zeta: float = 1.0
    efficiency: tuple = ()  # per thruster (default 1: healthy)
    t_fault: tuple = ()  # per thruster, s (default 0: from the start)
    stuck: tuple = ()  # per thruster, N: the thrust it is stuck at from t_fault on (None: not stuck)

    def validate(self) -> Thrusters:
        n = len(self.positions)
        for i, (e, t, f) in enumerate(zip(self.efficiencies(), self.fault_times(), self.stuck_thrusts()), 1):
            if not 0.0 <= e <= 1.0:
                raise ValueError(f"parameter thruster{i}.efficiency = {e!r} must be in [0, 1] (1 = healthy, 0 = dead)")
            if not math.isfinite(t):
                raise ValueError(f"parameter thruster{i}.t_fault = {t!r} is not a finite number")
            if f is not None and not -self.reverse <= f <= self.forward:
                raise ValueError(f"parameter thruster{i}.stuck_at = {f!r} N must be a thrust the thruster gives: "
                                 f"from -{self.reverse:g} (reverse) to {self.forward:g} N (forward)")
        if not (1 <= n <= MAX_THRUSTERS and len(self.directions) == n):
            raise ValueError(f"parameter thruster.count = {n!r} must be 1 to {MAX_THRUSTERS}, with a position "
                             "and a direction for each")
        for i, (r, e) in enumerate(zip(self.positions, self.directions), 1):
            for name, x in zip(("x", "y", "z", "ex", "ey", "ez"), (*r, *e)):
                if not math.isfinite(x):
                    raise ValueError(f"parameter thruster{i}.{name} = {x!r} is not a finite number")
            norm = math.sqrt(sum(x * x for x in e))
            if abs(norm - 1.0) > 1e-6:
                raise ValueError(f"thruster{i}'s direction (ex, ey, ez) = {tuple(e)!r} has length {norm:.6g}, not 1")
        for name in ("forward", "reverse", "tau"):
            value = getattr(self, name)
            if not (value > 0.0 and math.isfinite(value)):
                raise ValueError(f"parameter thruster.{name} = {value!r} must be > 0")
        if not (0.0 <= self.deadband < min(self.forward, self.reverse)):
            raise ValueError(f"parameter thruster.deadband = {self.deadband!r} must be >= 0 and below the limits")
        if not (isinstance(self.levels, int) and self.levels >= 1):
            raise ValueError(f"parameter thruster.levels = {self.levels!r} must be a whole number >= 1")
        for k, c in zip((1, 3, 5, 7, 9), self.curve):
            if not math.isfinite(c):
                raise ValueError(f"parameter thruster.curve.c{k} = {c!r} is not a finite number")
        if not (self.curve_value(1.0) > 0.0 and all(x > 0.0 for x in self.levels_thrust()[1:])):
            raise ValueError(f"thrust curve thruster.curve.c1..c9 = {tuple(self.curve)!r} is not positive on "
                             "(0, 1]: a forward command must give forward thrust")
        for name, rule in (("lag_zero", ">= 0"), ("lag_wn", ">= 0"), ("lag_zeta", "> 0")):
            value = getattr(self, name)
            if not (math.isfinite(value) and (value > 0.0 if rule == "> 0" else value >= 0.0)):
                raise ValueError(f"parameter thruster.{name.replace('_', '.')} = {value!r} must be {rule}")
        if self.lag_zero > 0.0 and self.lag_wn == 0.0:
            raise ValueError(f"parameter thruster.lag.zero = {self.lag_zero!r} needs thruster.lag.wn > 0 "
                             "(a zero without the second-order pair makes the lag pass steps straight through)")
        if cholesky_failure(_gram(self.allocation())) is not None:
            raise ValueError(f"the {n} thrusters (thruster1..{n}.x .. .ez) do not span all six DOF: their "
                             "allocation matrix B has rank below 6")
        return self

    def efficiencies(self) -> tuple:
        return tuple(self.efficiency) or (1.0,) * len(self.positions)

    def fault_times(self) -> tuple:
        return tuple(self.t_fault) or (0.0,) * len(self.positions)

    def stuck_thrusts(self) -> tuple:
        return tuple(self.stuck) or (None,) * len(self.positions)

    def curve_value(self, u: float) -> float:
        """The curve's polynomial at normalised command u (not yet scaled to the limits)."""
        c1, c3, c5, c7, c9 = self.curve
        u2 = u * u
        return u * (c1 + u2 * (c3 + u2 * (c5 + u2 * (c7 + u2 * c9))))

    def levels_thrust(self) -> list[float]:
        """Thrust of each forward command level k / levels as a fraction of the thrust at full command, from
        k = 0 up to the level of greatest thrust (a fitted curve may peak just below full command)."""
        full = self.curve_value(1.0)
        table = [self.curve_value(k / self.levels) / full for k in range(self.levels + 1)]
        return table[:table.index(max(table)) + 1]

    def allocation(self) -> list[list[float]]:
        """B (6 x n): the body force and moment of unit thrust on each thruster."""
        columns = []
        for (x, y, z), (a, b, c) in zip(self.positions, self.directions):
            columns.append([a, b, c, y * c - z * b, z * a - x * c, x * b - y * a])
        return [[col[i] for col in columns] for i in range(6)]

    def lag(self) -> tuple[list[list[float]], list[float], list[float]]:
        """(A, b, c) of the lag in controllable canonical form, unit gain at rest."""
        den = [self.tau, 1.0]  # coefficients, highest power first
        num = [1.0]
        if self.lag_wn > 0.0:
            den = _polymul(den, [1.0 / self.lag_wn ** 2, 2.0 * self.lag_zeta / self.lag_wn, 1.0])
            num = [self.lag_zero, 1.0]
        lead = den[0]
        a = [d / lead for d in den[1:]]  # s^n + a1 s^(n-1) + ... + an
        n = len(a)
        A = [[0.0] * n for _ in range(n)]
        for i in range(n - 1):
            A[i][i + 1] = 1.0
        A[n - 1] = [-a[n - 1 - j] for j in range(n)]
        b = [0.0] * (n - 1) + [1.0]
        padded = [0.0] * (n - len(num)) + [x / lead for x in num]  # b_(n-1) s^(n-1) + ... + b_0
        c = list(reversed(padded))
        return A, b, c


def rank(A, tol: float = 1e-9) -> int:
    """The rank of a matrix by Gaussian elimination with partial pivoting (pivots below tol count as 0)."""
    rows = [list(map(float, r)) for r in A]
    r = 0
    for col in range(len(rows[0]) if rows else 0):
        pivot = max(range(r, len(rows)), key=lambda i: abs(rows[i][col]), default=None)
        if pivot is None or abs(rows[pivot][col]) <= tol:
            continue
        rows[r], rows[pivot] = rows[pivot], rows[r]
        for i in range(r + 1, len(rows)):
            f = rows[i][col] / rows[r][col]
            rows[i] = [a - f * b for a, b in zip(rows[i], rows[r])]
        r += 1
        if r == len(rows):
            break
    return r


def _gram(B) -> list[list[float]]:
    return [[sum(x * y for x, y in zip(r1, r2)) for r2 in B] for r1 in B]


def pseudo_inverse(B) -> list[list[float]]:
    """B^+ = B^T (B B^T)^-1 (n x 6) of a 6 x n matrix of rank 6."""
    G_inv = inverse(_gram(B))
    n = len(B[0])
    return [[sum(B[k][j] * G_inv[k][i] for k in range(6)) for i in range(6)] for j in range(n)]


def _polymul(p, q) -> list[float]:
    out = [0.0] * (len(p) + len(q) - 1)
    for i, a in enumerate(p):
        for j, b in enumerate(q):
            out[i + j] += a * b
    return out


def _matmul(X, Y) -> list[list[float]]:
    return [[sum(a * b for a, b in zip(row, col)) for col in zip(*Y)] for row in X]


def expm(M) -> list[list[float]]:
    """e^M of a small square matrix: scaling and squaring of an 18-term Taylor series."""
    norm = max(sum(abs(x) for x in row) for row in M)
    s = max(0, math.ceil(math.log2(norm / 0.25))) if norm > 0.25 else 0
    X = [[x / 2.0 ** s for x in row] for row in M]
    n = len(M)
    E = [[1.0 if i == j else 0.0 for j in range(n)] for i in range(n)]
    term = [row[:] for row in E]
    for k in range(1, 19):
        term = [[x / k for x in row] for row in _matmul(term, X)]
        E = [[a + b for a, b in zip(r1, r2)] for r1, r2 in zip(E, term)]
    for _ in range(s):
        E = _matmul(E, E)
    return E


class ThrusterState:
    """The n thrusts, lagging their commands: the arrays ``params`` and ``state`` (offsets above) that the
    functions below and the plant's advance work on."""

    def __init__(self, thrusters: Thrusters):
        self.thrusters = thrusters.validate()
        self.B = thrusters.allocation()
        self.B_inv = pseudo_inverse(self.B)
        self.A, self.b, self.c = thrusters.lag()
        table = thrusters.levels_thrust()
        n = len(thrusters.positions)
        p = [0.0] * (TABLE + len(table))
        p[COUNT], p[ORDER], p[TOP] = n, len(self.b), len(table) - 1
        p[DEADBAND], p[FORWARD], p[REVERSE] = thrusters.deadband, thrusters.forward, thrusters.reverse
        for i, row in enumerate(self.B_inv):
            p[BINV + 6 * i:BINV + 6 * i + 6] = row
        for r, row in enumerate(self.B):
            p[BODY + MAX_THRUSTERS * r:BODY + MAX_THRUSTERS * r + n] = row
        for i, (e, t0, f) in enumerate(zip(thrusters.efficiencies(), thrusters.fault_times(),
                                           thrusters.stuck_thrusts())):
            p[EFFICIENCY + i], p[T_FAULT + i] = e, t0
            p[STUCK + i], p[STUCK_AT + i] = (0.0, 0.0) if f is None else (1.0, f)
        p[C_LAG:C_LAG + len(self.c)] = self.c
        p[TABLE:] = table
        self.params = array("d", p)
        state = [0.0] * STATE_SIZE
        state[GAIN:GAIN + n] = [1.0] * n  # healthy until a fault's time
        self.state = array("d", state)
        self.rank = 6
        self._ranked = self.gain
        self._h = None

    @property
    def thrust(self) -> list[float]:
        return self.state[THRUST:THRUST + len(self.B[0])].tolist()

    @property
    def gain(self) -> list[float]:
        """Each thruster's share of its lagged thrust now (0: dead or stuck)."""
        return self.state[GAIN:GAIN + len(self.B[0])].tolist()

    @property
    def saturated(self) -> int:
        return int(self.state[SATURATED])

    def prepare(self, h: float) -> None:
        """Make the lag's step over sub-steps of length h ready (computed once per h)."""
        if h != self._h:
            self._discretise(h)

    def settle(self) -> None:
        """After a step: the rank of the allocation with the faults now applied, if they changed."""
        gain = self.gain
        if gain != self._ranked:
            self._ranked = gain
            self.rank = rank([[b * g for b, g in zip(row, gain)] for row in self.B])

    def _discretise(self, h: float) -> None:
        """Exact zero-order-hold step of the lag over h, and the mean output over it, from one exponential
        of [[A, 0, b], [c, 0, 0], [0, 0, 0]] (state, output integral, held command)."""
        n = len(self.b)
        M = [self.A[i] + [0.0, self.b[i]] for i in range(n)] + [self.c + [0.0, 0.0], [0.0] * (n + 2)]
        E = expm([[x * h for x in row] for row in M])
        p = self.params
        for i in range(n):
            p[AD + MAX_ORDER * i:AD + MAX_ORDER * i + n] = array("d", E[i][:n])
            p[BD + i] = E[i][n + 1]
            p[C_MEAN + i] = E[n][i] / h
        p[D_MEAN] = E[n][n + 1] / h
        self._h = h


def thrusters_command(tp, ts, tau, command) -> None:
    """The thrust each driver is told to produce for the body force ``tau`` into ``command``: allocated
    (B^+ tau), then the dead band, the command level whose thrust on the curve is nearest (the lower on a
    tie), limited; and the number of thrusters told more than they give."""
    m = int(tp[COUNT])
    top = int(tp[TOP])
    peak = tp[TABLE + top]
    saturated = 0.0
    for i in range(m):
        f = 0.0
        for j in range(6):
            f = f + tp[BINV + 6 * i + j] * tau[j]
        scale = tp[FORWARD] if f > 0.0 else tp[REVERSE]
        if abs(f) > peak * scale:
            saturated = saturated + 1.0
        if abs(f) < tp[DEADBAND]:
            command[i] = 0.0
        else:
            s = abs(f) / scale
            lo = 0
            hi = top + 1
            while lo < hi:  # the first level whose thrust is not below s (bisect_left)
                mid = (lo + hi) // 2
                if tp[TABLE + mid] < s:
                    lo = mid + 1
                else:
                    hi = mid
            k = lo
            if k > top:
                k = top
            elif k > 0 and s - tp[TABLE + k - 1] <= tp[TABLE + k] - s:
                k = k - 1
            command[i] = math.copysign(tp[TABLE + k] * scale, f)
    ts[SATURATED] = saturated


def thrusters_substep(tp, ts, command, t: float, body) -> None:
    """A sub-step from time t with ``command`` held: each thruster's faults at t, its mean thrust over the
    sub-step (its gain times the lag's mean output, plus a stuck thrust), the lag's exact step; the mean
    body force B f into ``body``."""
    m = int(tp[COUNT])
    n = int(tp[ORDER])
    mean = [0.0] * MAX_THRUSTERS
    lagged = [0.0] * MAX_ORDER
    for i in range(m):
        on = t >= tp[T_FAULT + i] - EPS
        stuck = tp[STUCK + i] != 0.0
        ts[GAIN + i] = (0.0 if stuck else tp[EFFICIENCY + i]) if on else 1.0
        ts[OFFSET + i] = tp[STUCK_AT + i] if on and stuck else 0.0
        x = LAG + MAX_ORDER * i
        u = command[i]
        y = 0.0
        for j in range(n):
            y = y + tp[C_MEAN + j] * ts[x + j]
        mean[i] = ts[GAIN + i] * (y + tp[D_MEAN] * u) + ts[OFFSET + i]
        for r in range(n):
            a = 0.0
            for j in range(n):
                a = a + tp[AD + MAX_ORDER * r + j] * ts[x + j]
            lagged[r] = a + tp[BD + r] * u
        for r in range(n):
            ts[x + r] = lagged[r]
    for r in range(6):
        f = 0.0
        for i in range(m):
            f = f + tp[BODY + MAX_THRUSTERS * r + i] * mean[i]
        body[r] = f


def thrusters_output(tp, ts) -> None:
    """Each thruster's thrust now: its gain times the lag's output, plus a stuck thrust."""
    m = int(tp[COUNT])
    n = int(tp[ORDER])
    for i in range(m):
        y = 0.0
        for j in range(n):
            y = y + tp[C_LAG + j] * ts[LAG + MAX_ORDER * i + j]
        ts[THRUST + i] = ts[GAIN + i] * y + ts[OFFSET + i]
