"""The one FMI shell every FMU here shares, for either FMI version: a variable table declared as data.

A model lists its variables once (``VARIABLES``); this module keeps their values in ``self.v``, runs
the FMI state machine, guards every entry point and writes the parts of the model description both
versions share: SI units with base-unit exponents, min/max, output dependencies. The FMI-version
specific parts (registering the variables with pythonfmu or pythonfmu3, the names and signatures of
their entry points, their model-description dialects) are the adapters ``fmus/fmi2.py`` and
``fmus/fmi3.py``; an FMU's class is one adapter, the model and the adapter's pythonfmu base class.

No exception crosses the FMI boundary. pythonfmu's binary turns one into fmi2Fatal and then releases
the instance's Python references twice, so a later instantiation crashes the host; pythonfmu3's
turns one into fmi3Fatal. Every entry point is therefore guarded here: a bad value reference, a
call in the wrong state, a model that cannot go on are logged with status error, naming the
variable and value at fault, and the call returns what FMI allows (values of NaN, a refused step).
The loader shim (``fmus/loader.c``) turns a call during which an error was logged into an error
status for the host.

The values live in one table of doubles shared with the shim (:class:`Values`): the host's gets and
sets that need no check beyond the variable's kind and the phase are answered there, without Python;
everything else comes here.
"""

from __future__ import annotations

import _ctypes
import ctypes
import math
import os
import pickle
import re
from collections.abc import MutableMapping
from dataclasses import dataclass
from xml.etree.ElementTree import Element, SubElement

from plant.native import forced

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
KINDS = tuple(_KINDS.values())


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
    tunable: bool = False  # a parameter a host may set between steps; the model takes it at the next step

    @property
    def kind(self) -> str:
        return _KINDS[type(self.start)]


def vector(names, causality: str, units, description: str, starts=None, tunable: bool = False) -> list[Variable]:
    """Rows for the components of a vector quantity (``tau.X`` ... ``tau.N``)."""
    starts = starts if starts is not None else [0.0] * len(names)
    return [
        Variable(n, causality, float(s), u, f"{description} {n.split('.')[-1]}", tunable=tunable)
        for n, u, s in zip(names, units, starts)
    ]


# the access codes of the shim's table (fmus/loader.h): the kind in bits 0-1, "the shim may set it now" in bit 2
_KIND_CODES = {"Real": 1, "Integer": 2, "Boolean": 3}
_SETTABLE = 4
_CASTS = {kind: None if cast is float else cast for cast, kind in _KINDS.items()}  # Reals are read as stored


def _shared_table(binary: str | None, n: int, step) -> int | None:
    """The address of the table of ``n`` value references that the loader shim ``binary`` made for the instance
    it is creating, which it steps by calling ``step(t, h)``; or None: no such binary loaded in this process
    (RTLD_NOLOAD: never a second copy), or one that is not creating an instance (a build, a test constructing
    the class)."""
    noload = getattr(os, "RTLD_NOLOAD", None)
    if binary is None or noload is None:
        return None
    try:
        library = ctypes.CDLL(binary, mode=noload)
    except OSError:
        return None
    try:
        claim = library.auv_cosim_table
        claim.restype, claim.argtypes = ctypes.c_void_p, [ctypes.c_size_t, ctypes.py_object]
        return claim(n, step)
    except AttributeError:
        return None
    finally:  # the host's handle keeps the binary loaded; ours would keep it after the host unloads it
        _ctypes.dlclose(library._handle)


class Values(MutableMapping):
    """An instance's variable values by name, held as one double per value reference; Integer and Boolean
    variables read back as int and bool. With ``binary``, the loader shim that is creating the instance,
    the doubles are the shim's table, which the shim reads and writes for the host where the access codes
    kept here allow (fmus/loader.h, Table); otherwise this object owns them.

    ``rows``: (name, kind, causality) by value reference; ``step``: what the shim calls for a doStep (kept here,
    where the shim's borrowed reference needs it to live)."""

    def __init__(self, rows: list[tuple[str, str, str]], binary: str | None = None, step=None):
        n = len(rows)
        self._step = step
        base = _shared_table(binary, n, step)
        self.shared = bool(base)
        if base:
            self._values = (ctypes.c_double * n).from_address(base)
            self._access = (ctypes.c_ubyte * n).from_address(base + n * ctypes.sizeof(ctypes.c_double))
        else:
            self._values, self._access = (ctypes.c_double * n)(), (ctypes.c_ubyte * n)()
        # the doubles as a buffer, for a model's kernel to write its outputs into (value reference = index), and as
        # the ctypes array, whose slices a model's step writes lists into
        self.doubles = memoryview(self._values).cast("B").cast("d")
        self.array = self._values
        self._index = {name: (vr, _CASTS[kind]) for vr, (name, kind, _) in enumerate(rows)}
        self._rows = rows
        # names -> the value references they span, if contiguous Reals
        self._slices: dict[tuple, tuple[int, int] | None] = {}
        self.allow_sets(initialised=False)

    def allow_sets(self, initialised: bool) -> None:
        """Which variables the shim may set itself: inputs, and parameters until ``initialised`` (a tunable one
        set later comes here, to be marked for the model's next step)."""
        for vr, (_, kind, causality) in enumerate(self._rows):
            settable = causality == "input" or (causality == "parameter" and not initialised)
            self._access[vr] = _KIND_CODES[kind] | (_SETTABLE if settable else 0)

    def __getitem__(self, name):
        vr, cast = self._index[name]
        return self._values[vr] if cast is None else cast(self._values[vr])

    def __setitem__(self, name, value) -> None:
        self._values[self._index[name][0]] = value

    def __delitem__(self, name):
        raise TypeError("an FMU's variables cannot be removed")

    def __iter__(self):
        return iter(self._index)

    def __len__(self) -> int:
        return len(self._index)

    def _span(self, names: tuple) -> tuple[int, int] | None:
        """The value references ``names`` span, if they are Reals in table order with none between."""
        try:
            return self._slices[names]
        except KeyError:
            vrs = [self._index[n] for n in names]
            first = vrs[0][0] if vrs else 0
            contiguous = bool(vrs) and all(cast is None and vr == first + i for i, (vr, cast) in enumerate(vrs))
            span = self._slices[names] = (first, first + len(vrs)) if contiguous else None
            return span

    def span(self, names) -> tuple[int, int]:
        """The value references [first, end) that ``names`` occupy, Reals in table order with none between."""
        names = tuple(names)
        span = self._span(names)
        if span is None:
            raise ValueError(f"{names[0]} ... {names[-1]} are not one span of Reals in the table")
        return span

    def read(self, names) -> list:
        """The values of ``names``, in order."""
        names = names if type(names) is tuple else tuple(names)
        span = self._span(names)
        return self._values[span[0]:span[1]] if span else [self[n] for n in names]

    def write(self, names, values) -> None:
        """Set ``names`` to ``values`` (as many, in order)."""
        names = names if type(names) is tuple else tuple(names)
        span = self._span(names)
        if span:
            self._values[span[0]:span[1]] = values if type(values) in (list, tuple) else list(values)
        else:
            for name, value in zip(names, values, strict=True):
                self[name] = value


class CallRefused(Exception):
    """An FMI call that the standard does not allow here (wrong state, bad reference or value)."""


class TableSlave:
    """The FMU behaviour of a model whose variables come from the class attribute ``VARIABLES``.

    Subclasses implement ``initialize()`` and ``step(t, h)`` and raise ``ValueError`` with a message
    naming the bad variable; any exception is logged with status error, and every later doStep is
    refused, so the host sees the failure, reads why, and can still free the instance.

    An adapter (``fmus/fmi2.py``, ``fmus/fmi3.py``) precedes the model in the method resolution order
    and its pythonfmu base class follows it. The adapter provides ``declare(vr, row)`` (register one
    row with its pythonfmu), ``emit(msg, level)`` (log with status ok, warning or error) and the
    version's entry-point names.
    """

    VARIABLES: tuple[Variable, ...] = ()
    DESCRIPTION = ""  # the model description's one-line description
    STATE: tuple[str, ...] = ()  # attributes holding the model's state, for get/set FMU state
    # Do outputs depend on the inputs of the same communication point? (No for all our FMUs: each
    # computes its outputs inside do_step, so masters can step them in any order.)
    DIRECT_FEEDTHROUGH = False
    DEFAULT_EXPERIMENT = dict(start_time=0.0, stop_time=70.0, step_size=0.05)
    # for the adapters: Real variables after the table (FMI 3.0's time), and the folder under binaries/ of
    # the FMU's own binary, the loader shim whose table the values are kept in
    EXTRA_REALS: tuple[str, ...] = ()
    BINARIES: str | None = None

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.description = self.DESCRIPTION or None
        self.failure: str | None = None
        self.start_time = 0.0
        resources = getattr(self, "resources", None)
        binary = (os.path.join(resources, os.pardir, "binaries", self.BINARIES, f"{self.modelName}.so")
                  if resources and self.BINARIES else None)
        self.v = Values([(row.name, row.kind, row.causality) for row in self.VARIABLES]
                        + [(name, "Real", "independent") for name in self.EXTRA_REALS], binary, self._shim_step)
        self.phase = "instantiated"  # -> initialization -> stepping -> terminated
        # value reference -> variable row, per kind (the variables are numbered in table order)
        self._rows = dict(enumerate(self.VARIABLES))
        self._names = {kind: {vr: row.name for vr, row in self._rows.items() if row.kind == kind} for kind in KINDS}
        # what may be set: inputs and parameters until initialised (_settable), inputs and tunable
        # parameters after (_inputs); setting a tunable parameter then marks it for the model's next step
        self._settable = {kind: {vr: n for vr, n in names.items() if self._rows[vr].causality in ("input", "parameter")}
                          for kind, names in self._names.items()}
        self._inputs = {kind: {vr: n for vr, n in names.items() if self._rows[vr].causality == "input"
                               or self._rows[vr].tunable} for kind, names in self._names.items()}
        self._tunable = {row.name for row in self.VARIABLES if row.tunable}
        self.retuned: set[str] = set()  # tunable parameters set since the last step
        for vr, row in self._rows.items():
            self.v[row.name] = row.start
            self.declare(vr, row)

    @property
    def phase(self) -> str:
        return self._phase

    @phase.setter
    def phase(self, phase: str) -> None:
        self._phase = phase
        self.v.allow_sets(initialised=phase in ("stepping", "terminated"))

    # -- what a model implements ---------------------------------------------------------------------
    def initialize(self) -> None:
        """Check the parameters and build the model (called on exitInitializationMode)."""

    def step(self, t: float, h: float) -> None:
        raise NotImplementedError

    def restored(self) -> None:
        """Bind what a restored FMU state's model objects write to this instance's table (setFMUState)."""

    # -- helpers for models ----------------------------------------------------------------------------
    def get(self, names) -> list:
        return self.v.read(names)

    def put(self, names, values) -> None:
        self.v.write(names, values)

    def report_kernel(self, notice: str) -> None:
        """Log ``notice``, why the model runs interpreted, if it does: a warning, or status ok when the user asked
        for the interpreter (AUV_COSIM_PURE_PYTHON)."""
        if notice:
            self.report(notice, "ok" if forced() else "warning")

    def report(self, msg: str, level: str = "ok") -> None:
        """Log ``msg`` for this instance with status ``level`` (ok, warning or error)."""
        self.emit(f"{self.modelName} '{self.instance_name}': {msg}", level)

    # -- the FMI calls, for the adapters -------------------------------------------------------------
    def _refuse(self, call: str, err: BaseException) -> None:
        """Log why a call failed, with status error; the instance stays freeable."""
        text = str(err) if isinstance(err, (CallRefused, ValueError, ArithmeticError)) else \
            f"{type(err).__name__}: {err}"
        self.report(f"{call}: {text}", "error")

    def _start(self, start_time, call: str = "setupExperiment") -> None:
        try:
            if self.phase != "instantiated":
                raise CallRefused(f"the start time can be set only before enterInitializationMode "
                                  f"(the instance is in {self.phase})")
            if not math.isfinite(start_time):
                raise CallRefused(f"start time {start_time!r} is not finite")
            self.start_time = float(start_time)
        except BaseException as err:  # a host's Ctrl-C too: nothing may cross FMI
            self._refuse(call, err)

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

    def _step(self, current_time, step_size) -> bool:
        """One doStep; False (with the reason logged) if it was refused or failed."""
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

    def _shim_step(self, current_time, step_size) -> int:
        """A doStep as the loader shim makes it, past the runtime (fmus/loader.h, table_step): 0 done, 1 done with
        messages in the runtime's queue (``log_queue``, both runtimes'), which the shim has it pass on, 2 refused
        or failed."""
        if self._step(current_time, step_size):
            return 1 if self.log_queue else 0
        return 2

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
            if row.causality != "parameter":
                raise CallRefused(f"'{row.name}' is an {row.causality}: only inputs and parameters can be "
                                  "set") from None
            raise CallRefused(f"parameter '{row.name}' is fixed: it can only be set before exitInitializationMode "
                              f"(the instance is in {self.phase})") from None

    def _get(self, call: str, kind: str, vrs, cast, missing) -> list:
        # the binaries read back exactly len(vrs) items: on failure they are `missing`
        try:
            return [cast(self.v[name]) for name in self._lookup(self._names[kind], kind, vrs)]
        except BaseException as err:  # a host's Ctrl-C too: nothing may cross FMI
            self._refuse(call, err)
            return [missing] * len(vrs)

    def _set(self, call: str, kind: str, vrs, values) -> None:
        # values arrive from the binaries already typed (C doubles, ints, booleans)
        try:
            initialised = self.phase in ("stepping", "terminated")
            names = self._lookup((self._inputs if initialised else self._settable)[kind], kind, vrs)
            if len(values) != len(names):
                raise CallRefused(f"{len(names)} value references but {len(values)} values")
            self.v.update(zip(names, values))
            if initialised:
                self.retuned.update(self._tunable.intersection(names))
        except BaseException as err:  # a host's Ctrl-C too: nothing may cross FMI
            self._refuse(call, err)

    def _refuse_kind(self, call: str, kind: str, vrs, missing=0) -> list:
        """Refuse a call on a type this FMU has no variables of; ``missing`` per value asked for."""
        self._refuse(call, CallRefused(f"{self.modelName} has no {kind} variables"))
        return [missing] * len(vrs)

    # FMU state: the variable values, the phase and failure and the model objects, pickled. pythonfmu's
    # default copies only the variables, which would lose the integrator, observer and RNG states.
    def _get_fmu_state(self):
        try:
            state = {a: getattr(self, a, None) for a in ("failure", "phase", "retuned") + self.STATE}
            return pickle.dumps({"v": dict(self.v), **state})
        except BaseException as err:  # a host's Ctrl-C too: nothing may cross FMI
            self._refuse("getFMUState", err)
            return b""

    def _set_fmu_state(self, state):
        try:
            if not isinstance(state, bytes) or not state:
                raise CallRefused("not a state of this FMU")
            restored = pickle.loads(state)
            if not isinstance(restored, dict) or set(restored) != {"v", "failure", "phase", "retuned", *self.STATE}:
                raise CallRefused("not a state of this FMU")
            self.v.update(restored.pop("v"))
            for name, value in restored.items():
                setattr(self, name, value)
            self.restored()
        except BaseException as err:  # a host's Ctrl-C too: nothing may cross FMI
            self._refuse("setFMUState", err)

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        return state if isinstance(state, bytes) else b""

    @staticmethod
    def _fmu_state_from_bytes(state: bytes):
        return bytes(state) if isinstance(state, (bytes, bytearray)) else b""

    # -- the model description -------------------------------------------------------------------------
    def describe(self, root: Element, typed) -> dict[str, list[int]]:
        """Complete the model description ``root`` a pythonfmu wrote: unit definitions, units and bounds
        on each variable (``typed(element)``: the element that carries them) and its starts written to
        round-trip. Returns the value references of the outputs, the inputs and the parameters, by
        causality, in table order."""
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
        by_causality: dict[str, list[int]] = {"output": [], "input": [], "parameter": []}
        for sv in root.find("ModelVariables"):
            row = rows.get(sv.get("name"))
            if row is None:
                continue
            element = typed(sv)
            if row.unit and row.kind == "Real":
                element.set("unit", row.unit)
            if element.get("start") is not None and row.kind == "Real":
                element.set("start", repr(float(row.start)))
            for bound in ("min", "max"):
                if getattr(row, bound) is not None:
                    element.set(bound, repr(float(getattr(row, bound))))
            by_causality[row.causality].append(int(sv.get("valueReference")))
        return by_causality
