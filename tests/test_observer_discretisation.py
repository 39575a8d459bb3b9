"""Evidence for the STA discretisation at the 50 ms sample time (controller/observer.py).

The observer watches sigma_dot = f + d(t) with f known and d unknown: d is 0.2 until 5 s, 0.5 until
10 s, then 0.5 + 0.2 sin(0.5 t). Each candidate runs without and with measurement noise on sigma
(5 mm/s, Leonard's heave-velocity noise); we measure how fast d_hat converges after the step, its
chattering on the constant part without noise, its error on the slow sine, and its spread with noise.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.observer import StaObserver

H = 0.05
FINE = 100  # sigma is integrated exactly on a 0.5 ms grid, then sampled every 50 ms


def disturbance(t):
    return np.where(t < 5.0, 0.2, np.where(t < 10.0, 0.5, 0.5 + 0.2 * np.sin(0.5 * (t - 10.0))))


def run(scheme, substeps=1, noise=0.0, K1=1.5, K2=2.2, seed=0):
    t_fine = np.arange(0, round(20.0 / H) * FINE + 1) * (H / FINE)
    f = 0.3 * np.cos(0.7 * t_fine)  # a known, time-varying drift
    sigma_fine = np.concatenate([[0.0], np.cumsum((f + disturbance(t_fine))[:-1]) * (H / FINE)])
    t = t_fine[::FINE]
    sigma = sigma_fine[::FINE] + np.random.default_rng(seed).normal(0.0, noise, t.size)
    f_avg = np.array([np.mean(f[k * FINE:(k + 1) * FINE]) for k in range(t.size - 1)])  # the held input
    obs = StaObserver([K1] * 6, [K2] * 6, [1.0] * 6, h=H, scheme=scheme, substeps=substeps)
    d_hat = [obs.update(np.full(6, sigma[0]), None)[0]]
    for k in range(1, t.size):
        d_hat.append(obs.update(np.full(6, sigma[k]), np.full(6, f_avg[k - 1]))[0])
    # d_hat at sample k estimates d over the sample that just ended
    truth = disturbance(t - H / 2)
    return t, np.array(d_hat), truth


def metrics(scheme, substeps=1):
    t, d_hat, d = run(scheme, substeps)
    err = d_hat - d
    after_step = (t > 5.0) & (t < 10.0)
    outside = np.flatnonzero(np.abs(err[after_step]) > 0.01)
    settle = (outside[-1] + 1) * H if outside.size else 0.0
    constant = (t > 8.0) & (t < 10.0)
    sine = t > 14.0
    tn, dn, truth_n = run(scheme, substeps, noise=0.005)
    return {
        "settle after step (s)": settle,
        "chatter p-p, no noise": float(np.ptp(d_hat[constant])),
        "bias on constant": float(abs(np.mean(err[constant]))),
        "max error on sine": float(np.max(np.abs(err[sine]))),
        "error std with noise": float(np.std((dn - truth_n)[tn > 2.0])),
    }


CANDIDATES = {"implicit": ("implicit", 1), "explicit": ("explicit", 1), "explicit x10": ("explicit", 10)}


def test_discretisation_candidates_are_measured_and_implicit_wins():
    table = {name: metrics(*args) for name, args in CANDIDATES.items()}
    keys = list(next(iter(table.values())))
    print("\n" + " | ".join(["candidate".ljust(13)] + [k.rjust(22) for k in keys]))
    for name, row in table.items():
        print(" | ".join([name.ljust(13)] + [f"{row[k]:22.3e}" for k in keys]))
    imp, exp, sub = table["implicit"], table["explicit"], table["explicit x10"]
    # no chattering at all on a constant disturbance: the implicit sgn lands on zero exactly
    assert imp["chatter p-p, no noise"] < 1e-9
    # explicit Euler chatters by about h K2 at the sample time and never settles within 0.01
    assert exp["chatter p-p, no noise"] > 0.05 and exp["settle after step (s)"] > 4.0
    # ten explicit sub-steps remove the visible chatter but keep a lag on a varying disturbance
    # that the implicit scheme does not have (measured: 8.6e-3 against 2.6e-5)
    assert imp["max error on sine"] * 10 < sub["max error on sine"]
    assert imp["bias on constant"] < 1e-9
    assert imp["settle after step (s)"] <= sub["settle after step (s)"]
    # with noise the three spread alike (the sub-stepped scheme filters slightly more): no penalty
    assert imp["error std with noise"] <= 1.2 * min(exp["error std with noise"], sub["error std with noise"])


def test_two_explicit_sub_steps_by_hand():
    """K1 = 2, K2 = 3, h = 0.1 in two sub-steps of 0.05; the measurement moves from 0.02 to 0.1 and is
    interpolated (0.02 at the first sub-step, 0.06 at the second); drift f = 1; start sigma_hat = 0.06,
    d_hat = 0.5. Sub-step 1: err = 0.04, sigma_hat_dot = 1 - 2 sqrt(0.04) + 0.5 = 1.1, d_hat = 0.5 -
    0.05 x 1.5 = 0.425, sigma_hat = 0.06 + 0.05 x 1.1 = 0.115. Sub-step 2: err = 0.055, sigma_hat_dot =
    1 - 2 sqrt(0.055) + 0.425, d_hat = 0.35, sigma_hat = 0.115 + 0.05 sigma_hat_dot."""
    obs = StaObserver([2.0] * 6, [3.0] * 6, [1.0] * 6, h=0.1, scheme="explicit", substeps=2)
    obs.update([0.02] * 6, None)  # the first sample only initialises
    obs.sigma_hat, obs.d_hat = [0.06] * 6, [0.5] * 6
    d_hat = obs.update([0.1] * 6, [1.0] * 6)
    assert d_hat == pytest.approx([0.35] * 6, abs=1e-15)
    assert obs.sigma_hat == pytest.approx([0.115 + 0.05 * (1.0 - 2.0 * math.sqrt(0.055) + 0.425)] * 6, abs=1e-15)
