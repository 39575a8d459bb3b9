"""The FMI 2.0 adapter of the variable table (``fmus/table.py``), over pythonfmu.

An FMU's class is ``class AuvPlant(Fmi2Adapter, Model, Fmi2Slave)``: the entry points pythonfmu's
binary calls, the model's behaviour, pythonfmu's base class.
"""

from __future__ import annotations

import math
from xml.etree.ElementTree import Element, SubElement

from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Causality, Fmi2Status, Fmi2Variability
from pythonfmu.fmi2slave import Fmi2Slave
from pythonfmu.variables import Boolean, Integer, Real

from .table import TableSlave

_CLASSES = {"Boolean": Boolean, "Integer": Integer, "Real": Real}


class Fmi2Adapter:
    """The FMI 2.0 entry points of a :class:`~fmus.table.TableSlave`, by pythonfmu's names."""

    BINARIES = "linux64"  # where the FMU keeps its Linux binary, the loader shim

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.default_experiment = DefaultExperiment(**TableSlave.DEFAULT_EXPERIMENT)

    def declare(self, vr: int, row) -> None:
        tunable = Fmi2Variability.tunable if row.tunable else Fmi2Variability.fixed
        extra = {"variability": tunable} if row.causality == "parameter" else {}
        self.register_variable(_CLASSES[row.kind](
            row.name, causality=Fmi2Causality[row.causality], description=row.description or None,
            getter=lambda n=row.name: self.v[n], setter=lambda x, n=row.name: self.v.__setitem__(n, x), **extra))

    def emit(self, msg: str, level: str) -> None:
        # the loader shim passes the text on as it is, never as a printf format (fmus/loader_fmi2.c, relay)
        self.log(msg, Fmi2Status[level])

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._start(start_time)

    def do_step(self, current_time, step_size):
        return self._step(current_time, step_size)

    def get_real(self, vrs):
        return self._get("getReal", "Real", vrs, float, math.nan)

    def get_integer(self, vrs):
        return self._get("getInteger", "Integer", vrs, int, 0)

    def get_boolean(self, vrs):
        return self._get("getBoolean", "Boolean", vrs, bool, False)

    def get_string(self, vrs):
        return self._refuse_kind("getString", "String", vrs, "")

    def set_real(self, vrs, values):
        self._set("setReal", "Real", vrs, values)

    def set_integer(self, vrs, values):
        self._set("setInteger", "Integer", vrs, values)

    def set_boolean(self, vrs, values):
        self._set("setBoolean", "Boolean", vrs, values)

    def set_string(self, vrs, values):
        self._refuse_kind("setString", "String", vrs)

    def to_xml(self, model_options=None) -> Element:
        root = Fmi2Slave.to_xml(self, model_options or {})
        vrs = self.describe(root, typed=lambda sv: sv[0])
        # FMI 2.0's ModelStructure counts variables by their 1-based index in ModelVariables
        index = {int(sv.get("valueReference")): i for i, sv in enumerate(root.find("ModelVariables"), start=1)}
        structure = root.find("ModelStructure")
        for child in list(structure):
            structure.remove(child)
        if vrs["output"]:
            deps = " ".join(str(index[vr]) for vr in vrs["input"]) if self.DIRECT_FEEDTHROUGH else ""
            # FMI 2.0 2.2.8: initial outputs may depend on inputs, parameters (initial="exact"), time; ours on no input
            initial_deps = " ".join(str(index[vr]) for vr in vrs["parameter"])
            out_node = SubElement(structure, "Outputs")
            init_node = SubElement(structure, "InitialUnknowns")
            for vr in vrs["output"]:
                SubElement(out_node, "Unknown", {"index": str(index[vr]), "dependencies": deps})
                SubElement(init_node, "Unknown", {"index": str(index[vr]), "dependencies": initial_deps})
        return root
