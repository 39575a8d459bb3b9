"""The one FMI shell every FMU here shares: a variable table declared as data.

A slave lists its variables once (``VARIABLES``); this module registers them with pythonfmu, keeps
their values in ``self.v`` and writes a model description that strict importers accept: SI units
with base-unit exponents, min/max, output dependencies and the InitialUnknowns pythonfmu omits.

No exception crosses the FMI boundary. pythonfmu's binary turns one into fmi2Fatal and then releases
the instance's Python references twice, so a later instantiation crashes the host. Every entry point
pythonfmu calls is therefore guarded here: a bad value reference, a call in the wrong state, a model
that cannot go on are logged with status error, naming the variable and value at fault, and the
call returns what FMI allows (values of NaN, a refused step). The loader shim (``fmus/loader.c``)
turns a call during which an error was logged into fmi2Error for the host.
"""

from __future__ import annotations

import math
import pickle
import re
from dataclasses import dataclass
from xml.etree.ElementTree import Element, SubElement

from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Causality, Fmi2Status, Fmi2Variability
from pythonfmu.fmi2slave import Fmi2Slave
from pythonfmu.variables import Boolean, Integer, Real

# SI base-unit exponents (and factor) of the unit tokens we use, FMI 2.0 BaseUnit attributes.
_BASE = {
    "m": ({"m": 1}, 1.0),
    "s": ({"s": 1}, 1.0),
    "kg": ({"kg": 1}, 1.0),
    "rad": ({"rad": 1}, 1.0),
    "N": ({"kg": 1, "m": 1, "s": -2}, 1.0),
    "deg": ({"rad": 1}, math.pi / 180.0),
}
_KINDS = {bool: "Boolean", int: "Integer", float: "Real"}
_CLASSES = {"Boolean": Boolean, "Integer": Integer, "Real": Real}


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

    @property
    def kind(self) -> str:
        return _KINDS[type(self.start)]


def vector(names, causality: str, units, description: str, starts=None) -> list[Variable]:
    """Rows for the components of a vector quantity (``tau.X`` ... ``tau.N``)."""
    starts = starts if starts is not None else [0.0] * len(names)
    return [
        Variable(n, causality, float(s), u, f"{description} {n.split('.')[-1]}")
        for n, u, s in zip(names, units, starts)
    ]


class CallRefused(Exception):
    """An FMI call that the standard does not allow here (wrong state, bad reference or value)."""


class TableSlave(Fmi2Slave):
    """pythonfmu slave whose variables come from the class attribute ``VARIABLES``.

    Subclasses implement ``initialize()`` and ``step(t, h)`` and raise ``ValueError`` with a message
    naming the bad variable; any exception is logged with status error, and every later doStep is
    refused, so the host sees the failure, reads why, and can still free the instance.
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
        self.phase = "instantiated"  # -> initialization -> stepping -> terminated
        self.start_time = 0.0
        self.v: dict[str, float | int | bool] = {}
        # value reference -> variable row, per type (pythonfmu numbers the variables in order)
        self._rows = dict(enumerate(self.VARIABLES))
        self._names = {kind: {vr: row.name for vr, row in self._rows.items() if row.kind == kind}
                       for kind in _CLASSES}
        # what may still be set once initialised: inputs, not parameters
        self._inputs = {kind: {vr: n for vr, n in names.items() if self._rows[vr].causality == "input"}
                        for kind, names in self._names.items()}
        for row in self.VARIABLES:
            self.v[row.name] = row.start
            extra = {"variability": Fmi2Variability.fixed} if row.causality == "parameter" else {}
            self.register_variable(_CLASSES[row.kind](
                row.name, causality=Fmi2Causality[row.causality], description=row.description or None,
                getter=lambda n=row.name: self.v[n], setter=lambda x, n=row.name: self.v.__setitem__(n, x),
                **extra))

    # -- what a model implements ---------------------------------------------------------------------
    def initialize(self) -> None:
        """Check the parameters and build the model (called on exitInitializationMode)."""

    def step(self, t: float, h: float) -> None:
        raise NotImplementedError

    # -- helpers for models ----------------------------------------------------------------------------
    def get(self, names) -> list:
        return [self.v[n] for n in names]

    def put(self, names, values) -> None:
        self.v.update(zip(names, map(float, values)))

    def log(self, msg: str, status: Fmi2Status = Fmi2Status.ok, category: str | None = None, debug=None):
        # pythonfmu hands the text to the FMI logger as a printf format: a literal % must be doubled
        super().log(msg.replace("%", "%%"), status, category)

    # -- the FMI entry points pythonfmu calls ----------------------------------------------------------
    def _refuse(self, call: str, err: BaseException) -> None:
        """Log why a call failed, with status error; the instance stays freeable."""
        text = str(err) if isinstance(err, (CallRefused, ValueError, ArithmeticError)) else \
            f"{type(err).__name__}: {err}"
        self.log(f"{self.modelName} '{self.instance_name}': {call}: {text}", Fmi2Status.error)

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        try:
            if self.phase != "instantiated":
                raise CallRefused(f"setupExperiment is allowed only before enterInitializationMode "
                                  f"(the instance is in {self.phase})")
            if not math.isfinite(start_time):
                raise CallRefused(f"start time {start_time!r} is not finite")
            self.start_time = float(start_time)
        except BaseException as err:  # a host's Ctrl-C too: nothing may cross FMI
            self._refuse("setupExperiment", err)

    def enter_initialization_mode(self):
        try:
            if self.phase != "instantiated":
                raise CallRefused(f"enterInitializationMode called twice (the instance is in {self.phase})")
            self.phase = "initialization"
        except BaseException as err:  # a host's Ctrl-C too: nothing may cross FMI
            self._refuse("enterInitializationMode", err)

    def exit_initialization_mode(self):
        try:
            if self.phase != "initialization":
                raise CallRefused(f"exitInitializationMode without enterInitializationMode (the instance is "
                                  f"in {self.phase})")
            self.phase = "stepping"
            self.initialize()
        except BaseException as err:  # a host's Ctrl-C too: nothing may cross FMI
            self.failure = f"exitInitializationMode: {err}"
            self._refuse("exitInitializationMode", err)

    def do_step(self, current_time, step_size):
        try:
            if self.phase != "stepping":
                raise CallRefused(f"doStep is allowed only after exitInitializationMode (the instance is in "
                                  f"{self.phase})")
            if self.failure is not None:
                raise CallRefused(f"refusing to step after an earlier failure: {self.failure}")
            if not (step_size > 0.0 and math.isfinite(step_size) and math.isfinite(current_time)):
                raise CallRefused(f"doStep from t = {current_time!r} s by {step_size!r} s: the step must be "
                                  "a finite number > 0")
            self.step(current_time, step_size)
            return True
        except CallRefused as err:
            self._refuse("doStep", err)
        except BaseException as err:  # a host's Ctrl-C too: nothing may cross FMI
            self.failure = f"doStep at t = {current_time:.4f} s: {err}"
            self._refuse(f"doStep at t = {current_time:.4f} s", err)
        return False

    def terminate(self):
        self.phase = "terminated"

    def _lookup(self, table: dict, kind: str, vrs) -> list[str]:
        """Names of ``vrs`` in ``table`` (value reference -> name), or CallRefused saying why not."""
        try:
            return [table[vr] for vr in vrs]
        except (KeyError, TypeError):
            bad = next(vr for vr in vrs if vr not in table)
            row = self._rows.get(bad)
            if row is None:
                raise CallRefused(f"value reference {bad!r} is not a variable of {self.modelName}") from None
            if row.kind != kind:
                raise CallRefused(f"value reference {bad} ('{row.name}') is {row.kind}, not {kind}") from None
            raise CallRefused(f"parameter '{row.name}' can only be set before exitInitializationMode "
                              f"(the instance is in {self.phase})") from None

    def _get(self, call: str, kind: str, vrs, cast, missing) -> list:
        # pythonfmu reads back exactly len(vrs) items: on failure they are `missing`
        try:
            v = self.v
            return [cast(v[n]) for n in self._lookup(self._names[kind], kind, vrs)]
        except BaseException as err:  # a host's Ctrl-C too: nothing may cross FMI
            self._refuse(call, err)
            return [missing] * len(vrs)

    def _set(self, call: str, kind: str, vrs, values) -> None:
        # values arrive from pythonfmu's binary already typed (C doubles, ints, booleans)
        try:
            table = self._inputs[kind] if self.phase in ("stepping", "terminated") else self._names[kind]
            self.v.update(zip(self._lookup(table, kind, vrs), values))
        except BaseException as err:  # a host's Ctrl-C too: nothing may cross FMI
            self._refuse(call, err)

    def get_real(self, vrs):
        return self._get("getReal", "Real", vrs, float, math.nan)

    def get_integer(self, vrs):
        return self._get("getInteger", "Integer", vrs, int, 0)

    def get_boolean(self, vrs):
        return self._get("getBoolean", "Boolean", vrs, bool, False)

    def get_string(self, vrs):
        self._refuse("getString", CallRefused(f"{self.modelName} has no String variables"))
        return [""] * len(vrs)

    def set_real(self, vrs, values):
        self._set("setReal", "Real", vrs, values)

    def set_integer(self, vrs, values):
        self._set("setInteger", "Integer", vrs, values)

    def set_boolean(self, vrs, values):
        self._set("setBoolean", "Boolean", vrs, values)

    def set_string(self, vrs, values):
        self._refuse("setString", CallRefused(f"{self.modelName} has no String variables"))

    # FMU state: the variable values, the phase and failure and the model objects, pickled. pythonfmu's
    # default copies only the variables, which would lose the integrator, observer and RNG states.
    def _get_fmu_state(self):
        try:
            return pickle.dumps({a: getattr(self, a, None) for a in ("v", "failure", "phase") + self.STATE})
        except BaseException as err:  # a host's Ctrl-C too: nothing may cross FMI
            self._refuse("getFMUstate", err)
            return b""

    def _set_fmu_state(self, state):
        try:
            if not isinstance(state, bytes) or not state:
                raise CallRefused("not a state of this FMU")
            restored = pickle.loads(state)
            if not isinstance(restored, dict) or set(restored) != {"v", "failure", "phase", *self.STATE}:
                raise CallRefused("not a state of this FMU")
            for name, value in restored.items():
                setattr(self, name, value)
        except BaseException as err:  # a host's Ctrl-C too: nothing may cross FMI
            self._refuse("setFMUstate", err)

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        return state if isinstance(state, bytes) else b""

    @staticmethod
    def _fmu_state_from_bytes(state: bytes):
        return bytes(state) if isinstance(state, (bytes, bytearray)) else b""

    # -- the model description -------------------------------------------------------------------------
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
