"""Super-twisting disturbance observer (paper eq. 10-16), discretised at the controller's sample time.

With sigma = z2 + Gamma z1 and the known drift f = F(z) + Gamma z2 + M^-1 tau_eta,
    sigma_hat_dot = f - K1 phi1(sigma_tilde) + d_hat,   d_hat_dot = -K2 phi2(sigma_tilde),
    phi1(s) = |s|^(1/2) sgn(s),  phi2(s) = sgn(s) / 2,  sigma_tilde = sigma_hat - sigma.

Two discretisations over one sample h, from t_{k-1} to t_k, with f held at f_{k-1}:

* ``implicit`` (default): implicit Euler, after Acary & Brogliato (2010) and Brogliato, Polyakov &
  Efimov (2020). The set-valued sgn is evaluated at the new error, which has a closed form: with
  r = sigma_hat_{k-1} + h (f + d_hat_{k-1}) - sigma_k and k2 = K2 / 2, the error is exactly zero when
  |r| <= h^2 k2 (no chattering), otherwise sign(r) * xi^2 with xi the positive root of
  xi^2 + h K1 xi = |r| - h^2 k2.
* ``explicit``: forward Euler on the error of the previous sample, optionally split into n
  sub-steps with the measurement interpolated linearly between the two samples.

The measured evidence for the choice lives in ``tests/test_observer_discretisation.py``.

Gains. The paper's Theorem 2 claims K1, K2 > 0 suffice; for the STA they do not. The error dynamics
are s1' = -K1 |s1|^(1/2) sgn s1 + s2, s2' = -(K2/2) sgn s1 - d', the form of Levant's robust
differentiator (Levant 1998, Automatica 34(3), eq. 6) with lambda = K1, alpha = K2/2 and |d'| <= L.
Its sufficient condition for finite-time convergence is

    alpha > L  and  lambda^2 >= 4 L (alpha + L) / (alpha - L),  i.e.  K2/2 > L,  K1^2 >= 4 L (K2/2 + L) / (K2/2 - L).

From a declared bound L per DOF the default gains take alpha = 2 L, for which the smallest lambda the
condition allows is sqrt(12 L): K2 = 4 L, K1 = sqrt(12 L).
"""

from __future__ import annotations

import math
from array import array

SCHEMES = ("implicit", "explicit")
# Declared bounds on |d'| per DOF (m/s3, rad/s3): above the largest measured in the paper's scenarios
# (0.82 m/s3 in depth and 3.3 rad/s3 in yaw, scenario 4's pushes, README), with 20 % to spare.
DEFAULT_L = (1.0, 1.0, 1.0, 4.0, 4.0, 4.0)


def levant_gains(L: float) -> tuple[float, float]:
    """(K1, K2) for the bound L: alpha = K2/2 = 2 L and the smallest K1 Levant's condition allows."""
    return math.sqrt(12.0 * L), 4.0 * L


def levant_shortfall(name: str, K1: float, K2: float, L: float) -> str | None:
    """Why (K1, K2) does not meet Levant's condition for the bound L, and by how much; None if it does."""
    alpha = 0.5 * K2
    if not alpha > L:
        return (f"K2.{name} = {K2:g} is below what the declared L.{name} = {L:g} needs: K2/2 must exceed L, "
                f"so K2 > {2 * L:g} ({100 * (2 * L / K2 - 1):.0f} % more); convergence is not guaranteed")
    needed = math.sqrt(4.0 * L * (alpha + L) / (alpha - L))
    if K1 < needed:
        return (f"K1.{name} = {K1:g} is below what the declared L.{name} = {L:g} needs with K2 = {K2:g}: "
                f"K1 >= sqrt(4 L (K2/2 + L) / (K2/2 - L)) = {needed:.4g} ({100 * (needed / K1 - 1):.0f} % more); "
                "convergence is not guaranteed")
    return None


def sign(x: float) -> float:
    """sgn(x) of a float, 0 at 0 (numpy's sign without the call)."""
    return 1.0 if x > 0.0 else -1.0 if x < 0.0 else 0.0


def resolve_gains(dofs, L, K1, K2, checked) -> tuple[list[float], list[float], list[str]]:
    """K1 and K2 per DOF, a 0 replaced by the Levant default for that DOF's L, and for the DOF in
    ``checked`` why explicit gains miss the condition. Raises ValueError naming a bad parameter."""
    K1s, K2s, shortfalls = [], [], []
    for d, bound, k1, k2, check in zip(dofs, L, K1, K2, checked):
        if not (bound > 0.0 and math.isfinite(bound)):
            raise ValueError(f"parameter L.{d} = {bound!r} must be > 0 (a bound on the disturbance's rate)")
        for name, k in (("K1", k1), ("K2", k2)):
            if not (k >= 0.0 and math.isfinite(k)):
                raise ValueError(f"parameter {name}.{d} = {k!r} must be > 0, or 0 to derive it from L.{d}")
        default1, default2 = levant_gains(bound)
        k1, k2 = k1 or default1, k2 or default2
        shortfall = levant_shortfall(d, k1, k2, bound) if check else None
        if shortfall:
            shortfalls.append(shortfall)
        K1s.append(k1)
        K2s.append(k2)
    return K1s, K2s, shortfalls


# offsets into StaObserver.params and StaObserver.state, the arrays the kernel functions below work on
OBS_K1, OBS_K2, OBS_GAMMA, OBS_H, OBS_SCHEME, OBS_SUBSTEPS, OBS_PARAMS = 0, 6, 12, 18, 19, 20, 21
OBS_SIGMA_HAT, OBS_D_HAT, OBS_SIGMA_PREV, OBS_STARTED, OBS_STATE = 0, 6, 12, 18, 19


class StaObserver:
    """Per-DOF STA observer; gains are 6-vectors (diagonal K1, K2, Gamma). Its arithmetic is the functions
    below, in the subset plant/ccode.py translates: the controller's kernel runs them compiled."""

    def __init__(self, K1, K2, Gamma, h: float, scheme: str = "implicit", substeps: int = 1):
        self.K1 = [float(k) for k in K1]
        self.K2 = [float(k) for k in K2]
        self.Gamma = [float(k) for k in Gamma]
        for name, gains in (("K1", self.K1), ("K2", self.K2), ("Gamma", self.Gamma)):
            bad = [i for i, k in enumerate(gains) if not k > 0.0]
            if bad:
                raise ValueError(f"observer gain {name}[{bad[0]}] = {gains[bad[0]]!r} must be > 0 "
                                 "(the STA needs positive-definite gains)")
        if scheme not in SCHEMES:
            raise ValueError(f"observer scheme {scheme!r} is not one of {SCHEMES}")
        if not (isinstance(substeps, int) and substeps >= 1):
            raise ValueError(f"observer substeps = {substeps!r} must be an integer >= 1")
        self.h = h
        self.scheme = scheme
        self.substeps = substeps
        self.params = array("d", [*self.K1, *self.K2, *self.Gamma, float(h), float(SCHEMES.index(scheme)),
                                  float(substeps)])
        self.state = array("d", [0.0] * OBS_STATE)  # resized never: the compiled kernel holds its address

    @property
    def sigma_hat(self) -> list[float]:
        return self.state[OBS_SIGMA_HAT:OBS_SIGMA_HAT + 6].tolist()

    @sigma_hat.setter
    def sigma_hat(self, values) -> None:
        self.state[OBS_SIGMA_HAT:OBS_SIGMA_HAT + 6] = array("d", values)

    @property
    def d_hat(self) -> list[float]:
        return self.state[OBS_D_HAT:OBS_D_HAT + 6].tolist()

    @d_hat.setter
    def d_hat(self, values) -> None:
        self.state[OBS_D_HAT:OBS_D_HAT + 6] = array("d", values)

    def sigma(self, z1, z2) -> list[float]:
        """The auxiliary variable (10)."""
        out = [0.0] * 6
        sta_sigma(self.params, z1, z2, out)
        return out

    def drift(self, F, z2, Minv_tau_eta) -> list[float]:
        """The known part of sigma_dot (11): F(z) + Gamma z2 + M^-1 tau_eta."""
        out = [0.0] * 6
        sta_drift(self.params, F, z2, Minv_tau_eta, out)
        return out

    def update(self, sigma, f_prev) -> list[float]:
        """Take the new measurement sigma_k; ``f_prev`` is the drift held over the past sample
        (None at the first sample, which initialises sigma_hat = sigma, d_hat = 0). Returns d_hat."""
        f = [0.0] * 6 if f_prev is None else [float(x) for x in f_prev]
        sta_update(self.params, self.state, [float(x) for x in sigma], f, f_prev is not None)
        return self.d_hat


def sta_sigma(op, z1, z2, out) -> None:
    """sigma = z2 + Gamma z1 (10)."""
    for j in range(6):
        out[j] = z2[j] + op[OBS_GAMMA + j] * z1[j]


def sta_drift(op, F, z2, Minv_tau_eta, out) -> None:
    """f = F(z) + Gamma z2 + M^-1 tau_eta (11)."""
    for j in range(6):
        out[j] = F[j] + op[OBS_GAMMA + j] * z2[j] + Minv_tau_eta[j]


def sta_update(op, os, sigma, f, have_f: int) -> None:
    """One sample of the observer (params ``op``, state ``os``) at the new sigma_k, with the drift ``f`` held
    over the past sample if ``have_f``; the first sample initialises sigma_hat = sigma, d_hat = 0."""
    if os[OBS_STARTED] == 0.0 or not have_f:
        for j in range(6):
            os[OBS_SIGMA_HAT + j] = sigma[j]
    elif op[OBS_SCHEME] == 0.0:
        sta_implicit(op, os, sigma, f)
    else:
        sta_explicit(op, os, sigma, f)
    for j in range(6):
        os[OBS_SIGMA_PREV + j] = sigma[j]
    os[OBS_STARTED] = 1.0


def sta_implicit(op, os, sigma, f) -> None:
    h = op[OBS_H]
    for j in range(6):
        d = os[OBS_D_HAT + j]
        k2 = 0.5 * op[OBS_K2 + j]
        r = os[OBS_SIGMA_HAT + j] + h * (f[j] + d) - sigma[j]
        band = h * h * k2
        if abs(r) <= band:
            err = 0.0
            sgn = r / band  # the selected element of Sgn(err)
        else:
            hk1 = h * op[OBS_K1 + j]
            xi = 0.5 * (-hk1 + math.sqrt(hk1 * hk1 + 4.0 * (abs(r) - band)))
            sgn = sign(r)
            err = sgn * xi * xi
        os[OBS_D_HAT + j] = d - h * k2 * sgn
        os[OBS_SIGMA_HAT + j] = sigma[j] + err


def sta_explicit(op, os, sigma, f) -> None:
    n = int(op[OBS_SUBSTEPS])
    h = op[OBS_H] / n
    for i in range(n):
        for j in range(6):
            prev = os[OBS_SIGMA_PREV + j]
            measured = prev + (sigma[j] - prev) * (i / n)
            err = os[OBS_SIGMA_HAT + j] - measured
            sgn = sign(err)
            sigma_hat_dot = f[j] - op[OBS_K1 + j] * math.sqrt(abs(err)) * sgn + os[OBS_D_HAT + j]
            os[OBS_D_HAT + j] = os[OBS_D_HAT + j] - h * op[OBS_K2 + j] * 0.5 * sgn
            os[OBS_SIGMA_HAT + j] = os[OBS_SIGMA_HAT + j] + h * sigma_hat_dot
