"""The controller package's kernel: C translated (plant/ccode.py) from the Python functions a sample runs,
the controller's and the sources' (the references and the pushes).

Build-time only (fmus/build.py); no FMU imports it. The functions are the ones ``Controller.update``,
``Reference.sample`` and ``PulseTrain.sample`` call when they interpret: their text is the one source of both.
"""

from __future__ import annotations

import inspect

from plant import kinematics
from plant.ccode import PRELUDE, Signature, module_constants, translate

from . import disturbance, laws, nominal, observer, trajectory

A = "double*"
# every function of a sample, callees first, with its parameters' C types and its local arrays
SIGNATURES = {
    "wrap_angle": (kinematics, Signature({"a": "double"}, result="double")),
    "rotation": (kinematics, Signature({"phi": "double", "theta": "double", "psi": "double", "R": A})),
    "rates": (kinematics, Signature({"phi": "double", "theta": "double", "T": A}, errors={"SingularAttitudeError": 1})),
    "sign": (observer, Signature({"x": "double"}, result="double")),
    "sta_sigma": (observer, Signature({"op": A, "z1": A, "z2": A, "out": A})),
    "sta_drift": (observer, Signature({"op": A, "F": A, "z2": A, "Minv_tau_eta": A, "out": A})),
    "sta_implicit": (observer, Signature({"op": A, "os": A, "sigma": A, "f": A})),
    "sta_explicit": (observer, Signature({"op": A, "os": A, "sigma": A, "f": A}, longs={"n"})),
    "sta_update": (observer, Signature({"op": A, "os": A, "sigma": A, "f": A, "have_f": "long"})),
    "nominal_bias": (nominal, Signature({"nm": A, "eta": A, "eta_dot": A, "x": A, "out": A})),
    "to_earth": (laws, Signature({"R": A, "phi": "double", "theta": "double", "tau": A, "out": A})),
    "sample": (laws, Signature(
        dict.fromkeys(("p", "nm", "op", "os", "st", "inp", "out"), A),
        errors={"SingularAttitudeError": 1, "InputNotFinite": 2},
        arrays={"R": 9, "T": 9, **dict.fromkeys(("eta", "nu", "eta_d", "eta_d_dot", "eta_d_ddot",
                                                 "z1", "z2", "e", "e_dot", "sigma", "f_prev", "bias_z2", "bias_ref",
                                                 "F", "s", "K_sgn", "tau_eta", "tau_cmd", "tau", "applied",
                                                 "acting", "command", "mean", "minv_acting"), 6)})),
    "reference_sample": (trajectory, Signature({"wp": A, "t": "double", "out": A},
                                               longs={"base", "n", "lo", "hi", "mid", "i"})),
    "pulses_sample": (disturbance, Signature({"pulses": A, "n": "long", "t": "double", "out": A}, longs={"at", "dof"})),
}


def controller_source() -> str:
    """C of the controller package's kernel: ``sample`` and what it calls, ``reference_sample``, ``pulses_sample``."""
    modules = list(dict.fromkeys(m for m, _ in SIGNATURES.values()))
    source = "\n\n".join(inspect.getsource(getattr(m, name)) for name, (m, _) in SIGNATURES.items())
    body = translate(source, {name: sig for name, (_, sig) in SIGNATURES.items()}, module_constants(modules),
                     exported=("sample", "reference_sample", "pulses_sample"))
    return PRELUDE + "\n" + body
