"""The controller told a one-sample command delay (Jacobi coupling) while its command saturates: the observer's
drift must carry the command that was sent, saturated, into the next sample, on a case whose estimate is
known by hand (controller/laws.py, controller/observer.py)."""

from __future__ import annotations

import pytest

from controller.laws import Controller
from controller.nominal import NominalModel
from controller.observer import levant_gains

H = 0.05
M = 28.0
LIMIT = 65.0
# W = B: at rest the nominal model has no restoring force, so its drift F(z) is zero there
NOMINAL = NominalModel(m=M, W=M * 9.81, B=M * 9.81)
K2_Z = levant_gains(1.0)[1]  # the default observer's heave gain (L = 1): 4, so K2/2 = 2
REST = [0.0] * 6


def heave_step(delay: int, d: float) -> tuple[list, list]:
    """Three samples of RPD with a 10 m depth error, which asks 120 x 10 = 1,200 N of heave against 65 N.

    Samples 0 and 1 at rest: the first initialises the observer, the second sees sigma unchanged under a
    drift of zero (the vehicle at rest, the plant's first command 0): no disturbance. With delay 1 the
    command of sample 0 acts over [t1, t2]; the plant then moves as the nominal model says under the
    65 N that acted, plus a disturbance d: at t2 the heave rate is w = h (65 / m + d) and the depth still 0
    (sigma = w + Gamma z). Returns each sample's (tau, d_hat)."""
    ctrl = Controller(law="RPD", nominal=NOMINAL, Ts=H, delay=delay)
    eta_d = [0.0, 0.0, 10.0, 0.0, 0.0, 0.0]
    outputs = [ctrl.update(REST, REST, eta_d, REST, REST) for _ in range(2)]
    w = H * (LIMIT / M + d)
    outputs.append(ctrl.update(REST, [0.0, 0.0, w, 0.0, 0.0, 0.0], eta_d, REST, REST))
    return outputs


@pytest.mark.parametrize("d", [0.0, 0.05, -0.08])
def test_with_delay_1_the_observer_drift_uses_the_saturated_command_that_was_sent(d):
    """The implicit STA step (controller/observer.py): r = sigma_hat_1 + h (f_1 + d_hat_1) - sigma_2 with
    sigma_hat_1 = sigma_1 = 0, d_hat_1 = 0 and f_1 = 65 / m the drift of the command sent: r = -h d. While
    |r| <= h^2 K2/2 (|d| <= h K2/2 = 0.1 m/s2) the estimate is d_hat_2 = -h (K2/2) r / (h^2 K2/2) = d:
    exactly the disturbance that acted. A drift carrying the unsaturated 1,200 N instead puts r at
    h^2 (1200 - 65) / m = 0.10 m, twenty times the band, and the estimate jumps by -h K2/2 = -0.1 m/s2:
    the observer reads the thrusters' limit as a disturbance and winds up."""
    outputs = heave_step(delay=1, d=d)
    assert all(o.saturated for o in outputs) and all(o.tau[2] == LIMIT for o in outputs)
    assert outputs[0].tau_eta[2] == pytest.approx(1200.0)  # what was asked, before saturation
    assert [o.d_hat[2] for o in outputs[:2]] == [0.0, 0.0]
    assert outputs[2].d_hat[2] == pytest.approx(d, abs=1e-12)
    assert abs(d) <= H * K2_Z / 2  # the case is inside the band, where the estimate is exact


def test_without_the_delay_the_same_motion_reads_as_the_force_of_a_sample_early():
    """The control: told delay 0, the controller takes the 65 N of sample 1 as acting over [t1, t2] and
    the 65 N of sample 0 over [t0, t1], when the vehicle did not move: at t1 it sees a disturbance of
    -65 / m = -2.3 m/s2, outside the band, so its estimate moves by its largest step, -h K2/2."""
    outputs = heave_step(delay=0, d=0.0)
    assert outputs[1].d_hat[2] == pytest.approx(-H * K2_Z / 2)
