"""The one FMI shell every FMU here shares: a variable table declared as data.

A slave lists its variables once (``VARIABLES``); this module registers them with pythonfmu, keeps
their values in ``self.v`` and writes a model description that strict importers accept: SI units
with base-unit exponents, min/max, output dependencies and the InitialUnknowns pythonfmu omits.
"""

from __future__ import annotations

import math
import pickle
import re
from dataclasses import dataclass
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Status

# What a model raises for bad parameters or inputs, or a state it cannot continue from.
FAILURES = (ValueError, FloatingPointError, ZeroDivisionError)

# SI base-unit exponents (and factor) of the unit tokens we use, FMI 2.0 BaseUnit attributes.
_BASE = {
    "m": ({"m": 1}, 1.0),
    "s": ({"s": 1}, 1.0),
    "kg": ({"kg": 1}, 1.0),
    "rad": ({"rad": 1}, 1.0),
    "N": ({"kg": 1, "m": 1, "s": -2}, 1.0),
    "deg": ({"rad": 1}, math.pi / 180.0),
}


def base_unit(unit: str) -> tuple[dict[str, int], float]:
    """Exponents of SI base units and the factor of a unit written like ``N.m.s/rad`` or ``kg.m2``."""
    exps: dict[str, int] = {}
    factor = 1.0
    num, _, den = unit.partition("/")
    for sign, part in ((1, num), (-1, den)):
        for token in (t for t in part.split(".") if t not in ("", "1")):
            match = re.fullmatch(r"([a-zA-Z]+)(\d*)", token)
            if not match or match.group(1) not in _BASE:
                raise ValueError(f"unknown unit token {token!r} in {unit!r}")
            power = sign * int(match.group(2) or 1)
            base, f = _BASE[match.group(1)]
            factor *= f**power
            for k, e in base.items():
                exps[k] = exps.get(k, 0) + e * power
    return {k: e for k, e in exps.items() if e}, factor


@dataclass(frozen=True)
class Variable:
    """One row of an FMU's variable table. The type follows the start value (float, int, bool)."""

    name: str
    causality: str  # "parameter", "input" or "output"
    start: float | int | bool = 0.0
    unit: str | None = None
    description: str = ""
    min: float | None = None
    max: float | None = None


def vector(names, causality: str, units, description: str, starts=None) -> list[Variable]:
    """Rows for the components of a vector quantity (``tau.X`` ... ``tau.N``)."""
    starts = starts if starts is not None else [0.0] * len(names)
    return [
        Variable(n, causality, float(s), u, f"{description} {n.split('.')[-1]}")
        for n, u, s in zip(names, units, starts)
    ]


class TableSlave(Fmi2Slave):
    """pythonfmu slave whose variables come from the class attribute ``VARIABLES``.

    Subclasses implement ``initialize()`` and ``step(t, h)`` and raise ``ValueError`` (or
    ``FloatingPointError``) with a message naming the bad variable. No exception may cross the FMI
    boundary: pythonfmu turns it into fmi2Fatal and its binary cannot then free the instance safely.
    Instead the message is logged with status error and every later doStep returns fmi2Discard, so
    the host sees the failure, reads why, and can still free the instance.
    """

    VARIABLES: tuple[Variable, ...] = ()
    STATE: tuple[str, ...] = ()  # attributes holding the model's state, for fmi2Get/SetFMUstate
    # Do outputs depend on the inputs of the same communication point? (No for all our FMUs: each
    # computes its outputs inside do_step, so masters can step them in any order.)
    DIRECT_FEEDTHROUGH = False
    DEFAULT_EXPERIMENT = DefaultExperiment(start_time=0.0, stop_time=70.0, step_size=0.05)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.default_experiment = self.DEFAULT_EXPERIMENT
        self.failure: str | None = None
        self.start_time = 0.0
        self.v: dict[str, float | int | bool] = {}
        for var in self.VARIABLES:
            self.v[var.name] = var.start
            kind = {bool: Boolean, int: Integer, float: Real}[type(var.start)]
            extra = {}
            if var.causality == "parameter":
                extra["variability"] = Fmi2Variability.fixed
            self.register_variable(
                kind(
                    var.name,
                    causality=Fmi2Causality[var.causality],
                    description=var.description or None,
                    getter=lambda n=var.name: self.v[n],
                    setter=lambda x, n=var.name: self.v.__setitem__(n, x),
                    **extra,
                )
            )
        # value reference -> name of the Real variables, for the batched accessors below (pythonfmu
        # numbers the variables in order)
        self._real_names = {i: var.name for i, var in enumerate(self.VARIABLES) if type(var.start) is float}

    # fmi2GetReal / fmi2SetReal in one comprehension: pythonfmu's generic versions check each
    # variable's class and go through a getter per value, which is most of an FMI call's cost.
    def get_real(self, vrs):
        v, names = self.v, self._real_names
        try:
            return [v[names[r]] for r in vrs]
        except KeyError:
            return super().get_real(vrs)  # raises pythonfmu's TypeError for a non-Real reference

    def set_real(self, vrs, values):
        try:
            names = [self._real_names[r] for r in vrs]
        except KeyError:
            return super().set_real(vrs, values)
        self.v.update(zip(names, values))

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self.start_time = start_time

    def initialize(self) -> None:
        """Check the parameters and build the model (called on exitInitializationMode)."""

    def step(self, t: float, h: float) -> None:
        raise NotImplementedError

    def exit_initialization_mode(self):
        try:
            self.initialize()
        except FAILURES as err:
            self._fail(f"{self.modelName} '{self.instance_name}'", err)

    def do_step(self, current_time, step_size):
        if self.failure is None:
            try:
                self.step(current_time, step_size)
            except FAILURES as err:
                self._fail(f"{self.modelName} '{self.instance_name}' at t = {current_time:.4f} s", err)
        else:
            self.log(f"refusing to step: {self.failure}", Fmi2Status.error)
        return self.failure is None

    def _fail(self, where: str, err: Exception) -> None:
        self.failure = f"{where}: {err}"
        self.log(self.failure, Fmi2Status.error)

    # FMU state: the variable values, the failure flag and the model objects, pickled. pythonfmu's
    # default copies only the variables, which would lose the integrator, observer and RNG states.
    def _get_fmu_state(self):
        return pickle.dumps({a: getattr(self, a, None) for a in ("v", "failure") + self.STATE})

    def _set_fmu_state(self, state):
        for name, value in pickle.loads(state).items():
            setattr(self, name, value)

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        return state

    @staticmethod
    def _fmu_state_from_bytes(state: bytes):
        return bytes(state)

    def get(self, names) -> list:
        return [self.v[n] for n in names]

    def put(self, names, values) -> None:
        self.v.update(zip(names, map(float, values)))

    def to_xml(self, model_options=None) -> Element:
        root = super().to_xml(model_options or {})
        rows = {var.name: var for var in self.VARIABLES}
        units = sorted({var.unit for var in self.VARIABLES if var.unit})
        if units:
            defs = Element("UnitDefinitions")
            for u in units:
                exps, factor = base_unit(u)
                attrib = {k: str(e) for k, e in exps.items()}
                if factor != 1.0:
                    attrib["factor"] = repr(factor)
                SubElement(SubElement(defs, "Unit", {"name": u}), "BaseUnit", attrib)
            position = list(root).index(root.find("CoSimulation")) + 1
            root.insert(position, defs)
        outputs, inputs = [], []
        for index, sv in enumerate(root.find("ModelVariables"), start=1):
            row = rows[sv.get("name")]
            typed = sv[0]
            if row.unit and typed.tag == "Real":
                typed.set("unit", row.unit)
            for bound in ("min", "max"):
                if getattr(row, bound) is not None:
                    typed.set(bound, repr(float(getattr(row, bound))))
            if row.causality == "output":
                outputs.append(index)
            elif row.causality == "input":
                inputs.append(index)
        structure = root.find("ModelStructure")
        for child in list(structure):
            structure.remove(child)
        if outputs:
            deps = " ".join(map(str, inputs)) if self.DIRECT_FEEDTHROUGH else ""
            out_node = SubElement(structure, "Outputs")
            init_node = SubElement(structure, "InitialUnknowns")
            for i in outputs:
                SubElement(out_node, "Unknown", {"index": str(i), "dependencies": deps})
                # Initial outputs are computed from the parameters (and start inputs) in
                # exitInitializationMode: dependencies omitted = may depend on all of them.
                SubElement(init_node, "Unknown", {"index": str(i)})
        return root
