"""The FMI 3.0 adapter of the variable table (``fmus/table.py``), over pythonfmu3.

An FMU's class is ``class AuvPlant(Fmi3Adapter, Model, Fmi3Slave)``. The variables keep the value
references, names, units and descriptions of the FMI 2.0 build; FMI 2.0's Real and Integer are
FMI 3.0's Float64 and Int32. FMI 3.0 also wants the independent variable, ``time``: it comes after
the table, so every other value reference is the same in both versions.

Two things pythonfmu3 0.3's binary does not do are done here and in the loader shim:

* Its fmi3EnterInitializationMode drops the start time. The shim sets ``time`` just before it, which
  is the one moment this adapter accepts a value for ``time``: that is the start time.
* Its doStep reports only the status: the status returned here is error when the step was refused.
"""

from __future__ import annotations

import math
from xml.etree.ElementTree import Element, SubElement

from pythonfmu3.default_experiment import DefaultExperiment
from pythonfmu3.enums import Fmi3Causality, Fmi3Status, Fmi3Variability
from pythonfmu3.fmi3slave import Fmi3Slave, Fmi3StepResult
from pythonfmu3.variables import Boolean, Float64, Int32

from .table import CallRefused, TableSlave

_CLASSES = {"Boolean": Boolean, "Integer": Int32, "Real": Float64}
# the FMI 3.0 spelling of the capability flags the build passes (FMI 2.0 wrote FMUstate)
_SPELLING = {"canGetAndSetFMUstate": "canGetAndSetFMUState", "canSerializeFMUstate": "canSerializeFMUState"}
TIME = "time"


class Fmi3Adapter:
    """The FMI 3.0 entry points of a :class:`~fmus.table.TableSlave`, by pythonfmu3's names."""

    BINARIES = "x86_64-linux"  # where the FMU keeps its Linux binary, the loader shim
    EXTRA_REALS = (TIME,)  # its value reference follows the table's

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.default_experiment = DefaultExperiment(**TableSlave.DEFAULT_EXPERIMENT)
        self.time_reference = len(self.VARIABLES)
        self.v[TIME] = self.start_time
        self._names["Real"][self.time_reference] = TIME  # read like any Float64; set only as the start time
        self.register_variable(Float64(
            TIME, causality=Fmi3Causality.independent, variability=Fmi3Variability.continuous,
            description="simulation time", getter=lambda: self.v[TIME], setter=None), nested=False)

    def declare(self, vr: int, row) -> None:
        if row.causality == "parameter":
            variability = Fmi3Variability.tunable if row.tunable else Fmi3Variability.fixed
        else:
            variability = Fmi3Variability.continuous if row.kind == "Real" else Fmi3Variability.discrete
        self.register_variable(_CLASSES[row.kind](
            row.name, causality=Fmi3Causality[row.causality], variability=variability,
            description=row.description or None,
            getter=lambda n=row.name: self.v[n], setter=lambda x, n=row.name: self.v.__setitem__(n, x)), nested=False)

    def emit(self, msg: str, level: str) -> None:
        self.log(msg, Fmi3Status[level])  # pythonfmu3 passes the text on as it is, no printf format

    def setup_experiment(self, start_time):  # pythonfmu3's binary never calls it: see set_float64
        self._start(start_time, "enterInitializationMode")
        self.v[TIME] = self.start_time

    def _step(self, current_time, step_size) -> bool:
        if super()._step(current_time, step_size):
            self.v[TIME] = current_time + step_size
            return True
        return False

    def do_step(self, current_time, step_size):
        return Fmi3StepResult(status=Fmi3Status.ok if self._step(current_time, step_size) else Fmi3Status.error)

    def get_float64(self, vrs):
        return self._get("getFloat64", "Real", vrs, float, math.nan)

    def get_int32(self, vrs):
        return self._get("getInt32", "Integer", vrs, int, 0)

    def get_boolean(self, vrs):
        return self._get("getBoolean", "Boolean", vrs, bool, False)

    def get_int64(self, vrs):
        return self._refuse_kind("getInt64", "Int64", vrs)

    def get_uint64(self, vrs):
        return self._refuse_kind("getUInt64", "UInt64", vrs)

    def get_string(self, vrs):
        return self._refuse_kind("getString", "String", vrs, "")

    def set_float64(self, vrs, values):
        if self.time_reference not in vrs:
            self._set("setFloat64", "Real", vrs, values)
        elif len(vrs) == 1:  # the shim's start time (refused once initialisation has begun)
            self.setup_experiment(values[0])
        else:
            self._refuse("setFloat64", CallRefused(
                f"'{TIME}' is the independent variable: only the start time can be given, by "
                "fmi3EnterInitializationMode"))

    def set_int32(self, vrs, values):
        self._set("setInt32", "Integer", vrs, values)

    def set_boolean(self, vrs, values):
        self._set("setBoolean", "Boolean", vrs, values)

    def set_int64(self, vrs, values):
        self._refuse_kind("setInt64", "Int64", vrs)

    def set_uint64(self, vrs, values):
        self._refuse_kind("setUInt64", "UInt64", vrs)

    def set_string(self, vrs, values):
        self._refuse_kind("setString", "String", vrs)

    def to_xml(self, model_options=None) -> Element:
        options = model_options or {}
        root = Fmi3Slave.to_xml(self, options)
        # pythonfmu3 0.3 writes every co-simulation flag with the value of the last common one
        cosim = root.find("CoSimulation")
        for name, value in options.items():
            cosim.set(_SPELLING.get(name, name), str(value).lower())
        vrs = self.describe(root, typed=lambda sv: sv)
        deps = " ".join(map(str, vrs["input"])) if self.DIRECT_FEEDTHROUGH else ""
        # FMI 3.0 2.4.8: initial outputs may depend on inputs, parameters (initial="exact"), time; ours on no input
        initial_deps = " ".join(map(str, vrs["parameter"] + [self.time_reference]))
        structure = root.find("ModelStructure")
        for child in list(structure):
            structure.remove(child)
        for vr in vrs["output"]:
            SubElement(structure, "Output", {"valueReference": str(vr), "dependencies": deps})
        for vr in vrs["output"]:
            SubElement(structure, "InitialUnknown", {"valueReference": str(vr), "dependencies": initial_deps})
        return root
