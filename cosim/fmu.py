"""One FMU instance driven through fmpy's FMI 2.0 or 3.0 co-simulation API, addressed by variable names.

Every FMI call's status is checked; a failure raises :class:`FmuError` naming the instance, the call,
the simulation time and the messages the FMU logged. The two versions look alike from here: FMI 3.0's
Float64 and Int32 are spoken of as FMI 2.0's Real and Integer (:func:`kind`).
"""

from __future__ import annotations

import hashlib
import os
import pickle
import shutil
import tempfile
import time
import zipfile
from ctypes import CFUNCTYPE, PYFUNCTYPE, byref, c_void_p, cast
from dataclasses import dataclass
from pathlib import Path

import fmpy
import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    calloc,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2Real,
    fmi2ValueReference,
    free,
)
from fmpy.fmi3 import FMU3Slave, fmi3Boolean, fmi3Float64
from fmpy.logging import addLoggerProxy

from .errors import CosimError

STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")
# a variable's type in FMI 2.0 terms, whichever version declares it
KINDS = {"Real": "Real", "Float64": "Real", "Integer": "Integer", "Int32": "Integer", "Boolean": "Boolean",
         "String": "String"}


def kind(variable) -> str:
    """``Real``, ``Integer``, ``Boolean`` or ``String``: the FMI 2.0 name of a variable's type."""
    return KINDS.get(variable.type, variable.type)


@dataclass(frozen=True)
class _Api:
    """What FmuInstance calls in one FMI version."""

    prefix: str
    real: type  # the C type of a Real / Float64
    getter: str  # fmpy's method reading Reals
    setters: dict  # kind -> fmpy's method setting it
    state: str  # how fmpy's state methods spell "FMU state" (getFMUstate / getFMUState ...)
    deserialize: str

    def raw(self, method: str) -> str:
        """The C function behind one of fmpy's methods, for the loop's readers, writers and steppers."""
        return self.prefix + method[0].upper() + method[1:]


_APIS = {
    "2": _Api("fmi2", fmi2Real, "getReal", {"Real": "setReal", "Integer": "setInteger", "Boolean": "setBoolean",
                                            "String": "setString"}, "FMUstate", "deSerializeFMUstate"),
    "3": _Api("fmi3", fmi3Float64, "getFloat64", {"Real": "setFloat64", "Integer": "setInt32",
                                                  "Boolean": "setBoolean", "String": "setString"},
              "FMUState", "deserializeFMUState"),
}

# An FMU is extracted once per content on this machine, and its description parsed once per content and
# fmpy version, not once per process: a fresh process then loads the four FMUs without unzipping them or
# parsing their descriptions (about 70 and 75 ms of its 310). In a process, one entry per FMU file is looked
# up once, so a campaign worker that instantiates the same four FMUs hundreds of times hashes them once.
_EXTRACTED: dict[tuple, Path] = {}
_DESCRIPTIONS: dict[tuple, object] = {}
CACHE_ENV = "AUV_COSIM_CACHE"
KEEP = 64  # extracted FMUs kept in the cache; older ones go once they have been unused for IDLE_S
IDLE_S = 3600.0  # an entry this recently used may be open in another process and is never removed


def user_cache() -> Path:
    """The project's folder in the user's cache (``$XDG_CACHE_HOME``, else ``~/.cache``)."""
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "auv-cosim"


def cache_folder() -> Path:
    """Where extracted FMUs are kept: ``$AUV_COSIM_CACHE``, else ``fmus`` in the project's user cache."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV])
    return user_cache() / "fmus"


def file_key(path: Path) -> tuple:
    """What identifies an FMU file's content cheaply: its path, modification time and size."""
    stat = path.stat()
    return str(path.resolve()), stat.st_mtime_ns, stat.st_size


def _unzip(path: Path) -> Path:
    """The folder holding what a host runs of the FMU: its description, resources and this platform's
    binaries (not the documentation or other platforms' binaries), named by the SHA-256 of the file, so an
    FMU rebuilt or edited is another entry. An entry appears by one rename once whole: a process that dies
    while extracting leaves only its staging folder, and two that extract the same FMU keep the first."""
    key = file_key(path)
    if key not in _EXTRACTED:
        root = cache_folder()
        folder = root / hashlib.sha256(path.read_bytes()).hexdigest()[:32]
        if not folder.is_dir():
            root.mkdir(parents=True, exist_ok=True)
            staging = tempfile.mkdtemp(prefix=".extracting-", dir=root)
            try:
                extract(str(path), unzipdir=staging, include=_needed_at_run_time)
            except BaseException:
                shutil.rmtree(staging, ignore_errors=True)
                raise
            try:
                os.rename(staging, folder)
            except OSError:
                shutil.rmtree(staging, ignore_errors=True)
                if not folder.is_dir():
                    raise  # else another process published the same content first
            _prune(root)
        _EXTRACTED[key] = folder
    os.utime(_EXTRACTED[key])  # its last use, which keeps it from pruning
    return _EXTRACTED[key]


def _needed_at_run_time(name: str) -> bool:
    return name == "modelDescription.xml" or name.startswith(
        ("resources/", f"binaries/{fmpy.platform}/", f"binaries/{fmpy.platform_tuple}/"))


def _prune(root: Path) -> None:
    """Remove the entries (and staging folders) beyond the KEEP most recently used, once unused for IDLE_S."""
    entries = []
    for entry in root.iterdir():
        try:
            entries.append((entry.stat().st_mtime, entry))
        except FileNotFoundError:  # removed meanwhile by another process
            pass
    entries.sort(reverse=True)
    now = time.time()
    for used, entry in entries[KEEP:]:
        if now - used > IDLE_S:
            shutil.rmtree(entry, ignore_errors=True)


def _description(path: Path):
    """The FMU's parsed model description (read-only for its users), not checked against the FMI schema:
    ``auv-cosim validate`` does that (it was half of parsing the four descriptions in a fresh process)."""
    key = file_key(path)
    if key not in _DESCRIPTIONS:
        folder = _unzip(path)
        parsed = folder / f"modelDescription.fmpy-{fmpy.__version__}.pickle"
        try:
            _DESCRIPTIONS[key] = pickle.loads(parsed.read_bytes())
        except (OSError, pickle.UnpicklingError, EOFError, AttributeError, ImportError):  # not yet parsed here
            _DESCRIPTIONS[key] = read_model_description(str(folder / "modelDescription.xml"), validate=False)
            staged = parsed.with_name(f".{parsed.name}.{os.getpid()}")
            staged.write_bytes(pickle.dumps(_DESCRIPTIONS[key]))
            staged.replace(parsed)  # atomic: another process may write the same file
    return _DESCRIPTIONS[key]


def materialize(fmus: dict[str, bytes]) -> Path:
    """A folder holding the FMU files given as data (name -> bytes), written once per content.

    Campaign workers get the FMUs this way rather than as paths into the client's disk."""
    digest = hashlib.sha256(b"".join(n.encode() + b"\0" + data for n, data in sorted(fmus.items()))).hexdigest()
    folder = Path(tempfile.gettempdir()) / "auv-cosim-fmus" / digest[:16]
    for name, data in fmus.items():
        path = folder / name
        if not path.exists():
            folder.mkdir(parents=True, exist_ok=True)
            staged = path.with_name(f".{name}.{os.getpid()}")
            staged.write_bytes(data)
            staged.replace(path)  # atomic: another worker process may write the same file
    return folder


class FmuError(CosimError):
    """An FMU refused a call, or a name or value given to it was wrong."""


class FmuInstance:
    """Instantiate, parameterise and initialise one FMU; then set inputs, step and read outputs.

    Use as a context manager (or call :meth:`close`) so the instance is always freed.
    """

    def __init__(self, path: str | Path, name: str, parameters: dict | None = None, start_time: float = 0.0,
                 stop_time: float | None = None):
        self.path = Path(path)
        self.name = name
        self.time = start_time
        self.messages: list[tuple[str, str]] = []
        if not self.path.exists():
            raise FmuError(f"{name}: FMU file {self.path} does not exist (run 'auv-cosim build')")
        if not zipfile.is_zipfile(self.path):
            raise FmuError(f"{name}: {self.path} is not an FMU (not a zip archive)")
        try:
            self._dir = str(_unzip(self.path))
        except Exception as err:  # a full or read-only cache, a damaged member, a name fmpy refuses
            raise FmuError(f"{name}: {self.path} could not be extracted into {cache_folder()}: {err}") from None
        try:
            self.md = _description(self.path)
        except Exception as err:  # fmpy raises what its XML and zip readers raise
            raise FmuError(f"{name}: {self.path} has no readable modelDescription.xml: {err}") from None
        self.variables = {v.name: v for v in self.md.modelVariables}
        self.fmi = self.md.fmiVersion[0]
        if self.fmi not in _APIS or self.md.coSimulation is None:
            raise FmuError(f"{name}: {self.path.name} is not an FMI 2.0 or 3.0 co-simulation FMU "
                           f"(fmiVersion {self.md.fmiVersion})")
        self._api = _APIS[self.fmi]
        self._alive = False
        try:
            if self.fmi == "2":
                self._slave = FMU2Slave(guid=self.md.guid, unzipDirectory=self._dir,
                                        modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
                self._callbacks = self._make_callbacks()
                self._fmi("instantiate", callbacks=self._callbacks, loggingOn=True)
            else:
                self._slave = FMU3Slave(guid=self.md.instantiationToken, unzipDirectory=self._dir,
                                        modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
                self._fmi("instantiate", loggingOn=True, logMessage=self._log3)
            self._alive = True
            self._initialise(parameters, start_time, stop_time)
        except BaseException:
            self.close()
            raise

    def _initialise(self, parameters: dict | None, start_time: float, stop_time: float | None) -> None:
        self.set_parameters(parameters or {})
        if self.fmi == "2":
            self._fmi("setupExperiment", startTime=start_time, stopTime=stop_time)
            self._fmi("enterInitializationMode")
        else:
            self._fmi("enterInitializationMode", startTime=start_time, stopTime=stop_time)
        self._fmi("exitInitializationMode")

    def reset(self, parameters: dict | None = None, start_time: float = 0.0, stop_time: float | None = None) -> None:
        """Back to the state of a new instance (fmi2Reset / fmi3Reset), then parameterised and initialised as
        the constructor does: what a campaign worker does between runs instead of instantiating again."""
        del self.messages[:]
        if self.fmi == "2":  # the logger routes by instance name: take the route back from any newer namesake
            _ROUTES[self.name] = self.messages
        self.time = start_time
        try:
            self._fmi("reset")
            self._initialise(parameters, start_time, stop_time)
        except BaseException:
            self.close()
            raise

    def _log3(self, env, status, category, message) -> None:
        # FMI 3.0's logger is not variadic: each instance has its own callback
        self.messages.append(_entry(status, message))

    # -- names -----------------------------------------------------------------------------------
    def variable(self, name: str):
        try:
            return self.variables[name]
        except KeyError:
            raise FmuError(f"{self.name}: {self.path.name} has no variable {name!r}") from None

    def value_references(self, names) -> list[int]:
        return [self.variable(n).valueReference for n in names]

    def names(self, causality: str) -> list[str]:
        return [v.name for v in self.md.modelVariables if v.causality == causality]

    def logged_warnings(self) -> list[str]:
        """The distinct warnings the FMU logged so far, in order, each prefixed with this instance's name
        and file."""
        texts = dict.fromkeys(_clean(m) for status, m in self.messages if status == "warning")
        return [f"{self.name} ({self.path.name}): {text}" for text in texts]

    # -- values ----------------------------------------------------------------------------------
    def set_parameters(self, values: dict) -> None:
        by_type: dict[str, tuple[list, list]] = {}
        for name, value in values.items():
            var = self.variable(name)
            if var.causality != "parameter":
                raise FmuError(f"{self.name}: {name!r} is an {var.causality}, not a parameter")
            vrs, vals = by_type.setdefault(kind(var), ([], []))
            vrs.append(var.valueReference)
            vals.append(_coerce(var, value, self.name))
        for type_, (vrs, vals) in by_type.items():
            self._fmi(self._api.setters[type_], vrs, vals)

    def set_real(self, vrs: list[int], values) -> None:
        self._fmi(self._api.setters["Real"], vrs, list(values))

    def get_real(self, vrs: list[int]) -> np.ndarray:
        return np.array(self._fmi(self._api.getter, vrs))

    def reader_at(self, names):
        """A function writing the current values of ``names`` to the doubles at an address it is given (a row of
        the master's log): one fmi2GetReal (fmi3GetFloat64), no Python float made."""
        vrs = self.value_references(names)
        method = self._api.getter
        call, (component, refs, n, _, *tail) = self._raw_values(method, vrs, addressed=True)
        messages = self.messages  # the same list for the instance's life

        def read(at: int) -> None:
            seen = len(messages)
            status = call(component, refs, n, at, *tail)
            if status or len(messages) != seen:  # ok with nothing logged needs no check
                self._check(method, status, seen)

        return read

    def reader(self, names):
        """A function returning the current values of ``names`` as a new list (:meth:`reader_at`)."""
        values = np.empty(len(names))
        read, at = self.reader_at(names), values.ctypes.data

        def listed() -> list[float]:
            read(at)
            return values.tolist()

        return listed

    def writer_from(self, names):
        """(send, values): ``send()`` sets ``names`` from the array ``values``, which the caller fills; one
        fmi2SetReal (fmi3SetFloat64), buffers made once."""
        vrs = self.value_references(names)
        method = self._api.setters["Real"]
        call, args = self._raw_values(method, vrs)
        values = np.frombuffer(args[3], dtype=np.float64)  # a view of the call's own buffer
        messages = self.messages

        def send() -> None:
            seen = len(messages)
            status = call(*args)
            if status or len(messages) != seen:
                self._check(method, status, seen)

        return send, values

    def writer(self, names):
        """A function setting ``names`` from a sequence of floats (:meth:`writer_from`)."""
        send, values = self.writer_from(names)

        def write(given) -> None:
            values[:] = given
            send()

        return write

    def stepper(self, step_size: float):
        """A function stepping from a given time by ``step_size``: the raw fmi2DoStep (fmi3DoStep), status
        checked."""
        call, component = self._raw("doStep"), self._slave.component
        flags = [fmi3Boolean(), fmi3Boolean(), fmi3Boolean()]
        extra = () if self.fmi == "2" else (*map(byref, flags), byref(fmi3Float64()))
        messages = self.messages

        def step(t: float) -> None:
            self.time = t
            seen = len(messages)
            status = call(component, t, step_size, 1, *extra)
            if status or len(messages) != seen:
                self._check("doStep", status, seen)
            self.time = t + step_size

        return step

    def _raw_values(self, method: str, vrs: list[int], addressed: bool = False):
        """The C function behind fmpy's ``method`` and its arguments for ``vrs``: made once, so the loop's calls
        build nothing (FMI 3.0 passes the number of values too). The values are a buffer made here, or with
        ``addressed`` an address the caller passes in their place (the function then takes one)."""
        n = len(vrs)
        buf = None if addressed else (self._api.real * n)()
        args = (self._slave.component, (fmi2ValueReference * n)(*vrs), n, buf) + (() if self.fmi == "2" else (n,))
        return self._raw(method, values_at=3 if addressed else None), args

    def _raw(self, method: str, values_at: int | None = None):
        """The C function behind fmpy's ``method``, for the loop; with ``values_at``, that argument is taken as an
        address. pythonfmu's binaries (ours, and any PythonFMU or PythonFMU3 build) take the GIL for the whole of
        every call, so one is called holding it: ctypes would release it only for the binary to take it back
        (profiled: 6 us a step for our four FMUs). Any other FMU is called as fmpy calls it, the GIL released
        for the host's other threads."""
        function = self._slave._functions[self._api.raw(method)]
        argtypes = list(function.argtypes)
        if values_at is not None:
            argtypes[values_at] = c_void_p
        held = "PythonFMU" in (self.md.generationTool or "")
        if not held and values_at is None:
            return function
        return (PYFUNCTYPE if held else CFUNCTYPE)(function.restype, *argtypes)(cast(function, c_void_p).value)

    def _check(self, what: str, status: int, seen: int) -> None:
        """Raise if a raw call (fmpy's method ``what``) returned worse than a warning or logged an error. Run
        after a call of the loop that returned other than ok or logged something."""
        if status > 1 or (len(self.messages) != seen and _errors_logged(self.messages[seen:])):
            raise FmuError(self._describe(what, seen, f"{self._api.raw(what)} returned {_status(status)}"))

    def set(self, names, values) -> None:
        self.set_real(self.value_references(names), [float(x) for x in values])

    def get(self, names) -> np.ndarray:
        return self.get_real(self.value_references(names))

    def do_step(self, step_size: float, time: float | None = None) -> None:
        """Step from ``time`` (default: where the last step ended). Masters pass t_k = t0 + k h
        so that no rounding accumulates over thousands of steps."""
        self.time = self.time if time is None else time
        self._fmi("doStep", self.time, step_size)
        self.time += step_size

    # -- FMU state (rollback, warm starts) --------------------------------------------------------
    def get_state(self):
        return self._fmi(f"get{self._api.state}")

    def set_state(self, state) -> None:
        self._fmi(f"set{self._api.state}", state)

    def serialize_state(self, state) -> bytes:
        return bytes(self._fmi(f"serialize{self._api.state}", state))

    def deserialize_state(self, data: bytes):
        return self._fmi(self._api.deserialize, data)

    # -- life cycle ------------------------------------------------------------------------------
    def close(self) -> None:
        """Terminate (if possible) and free the instance; safe to call more than once."""
        if self._alive:
            try:
                self._slave.terminate()
            except FMICallException:
                pass  # a failed instance may refuse to terminate; freeing it is still allowed
            self._slave.freeInstance()
            self._alive = False

    def __enter__(self) -> FmuInstance:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- internals -------------------------------------------------------------------------------
    def _fmi(self, method: str, *args, **kwargs):
        """fmpy's ``method`` called with ``args``; a non-OK status or an error the FMU logged during the call
        raises FmuError."""
        seen = len(self.messages)
        try:
            result = getattr(self._slave, method)(*args, **kwargs)
        except FMICallException as err:
            raise FmuError(self._describe(method, seen, str(err))) from None
        except Exception as err:
            if method != "instantiate":
                raise
            raise FmuError(self._describe(method, seen, str(err))) from None
        if _errors_logged(self.messages[seen:]):
            raise FmuError(self._describe(method, seen, "error logged"))
        return result

    def _describe(self, what: str, seen: int, err: str) -> str:
        logged = [m for status, m in self.messages[seen:] if status in ("error", "fatal", "warning")]
        detail = "; ".join(_clean(m) for m in logged[-3:]) or err
        return f"{self.name} ({self.path.name}): {what} failed at t = {self.time:.4f} s: {detail}"

    def _make_callbacks(self):
        _ROUTES[self.name] = self.messages
        return _shared_callbacks()


# fmpy's native proxy (it formats the variadic FMI message) keeps one Python logger per process,
# so every instance shares one callback and the messages are routed by instance name.
_ROUTES: dict[str, list] = {}
_CALLBACKS: list = []


def _route(env, instance, status, category, message):
    name = instance.decode(errors="replace") if instance else ""
    _ROUTES.setdefault(name, []).append(_entry(status, message))


def _status(code: int) -> str:
    return STATUS[code] if 0 <= code < len(STATUS) else str(code)


def _entry(status: int, message: bytes | None) -> tuple[str, str]:
    """A logged message as kept: its status's name and its text (UTF-8, undecodable bytes replaced)."""
    return _status(status), message.decode(errors="replace") if message else ""


def _errors_logged(messages) -> bool:
    return any(status in ("error", "fatal") for status, _ in messages)


def _shared_callbacks():
    if not _CALLBACKS:
        logger = fmi2CallbackLoggerTYPE(_route)
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = logger
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(byref(callbacks))
        _CALLBACKS.extend([callbacks, logger])  # kept alive for the life of the process
    return _CALLBACKS[0]


def _coerce(var, value, instance: str):
    try:
        if kind(var) == "Real":
            return float(value)
        if kind(var) == "Integer":
            if isinstance(value, bool) or int(value) != value:
                raise ValueError
            return int(value)
        if kind(var) == "Boolean":
            if not isinstance(value, bool):
                raise ValueError
            return value
        return str(value)
    except (TypeError, ValueError):
        raise FmuError(f"{instance}: parameter {var.name} is {kind(var)}; got {value!r}") from None


def _clean(message: str) -> str:
    """Strip pythonfmu's wrapper from a Python exception message (an FMU not of this project that lets
    one cross FMI): keep the exception's own text."""
    text = message.strip()
    if "Fatal py exception encountered" in text:
        text = text.splitlines()[-1]
        for prefix in ("ValueError(", "RuntimeError(", "FloatingPointError("):
            if text.startswith(prefix) and text.endswith(")"):
                text = text[len(prefix) + 1:-2]
    return text
