"""The models' compiled kernels: finding and loading them, and falling back to the interpreter.

A kernel is a plain C shared library (no Python ABI: one file serves every Python on its platform),
translated from the models' own Python by ``plant/ccode.py`` and compiled by ``fmus/build.py`` into the
package folder it belongs to (``plant/``, ``controller/``), inside every FMU that carries that package.
It is called through ctypes, which the standard library has. Where it cannot load (another platform,
no compiler when the FMU was built, a file removed) the interpreted Python runs instead and gives the
same numbers; ``AUV_COSIM_PURE_PYTHON=1`` chooses that on purpose.
"""

from __future__ import annotations

import ctypes
import os
import platform
import sys
from array import array
from functools import partial
from pathlib import Path

PURE_PYTHON = "AUV_COSIM_PURE_PYTHON"
_loaded: dict[Path, tuple[ctypes.PyDLL | None, str]] = {}


def library_name(kernel: str) -> str:
    """The kernel's file name for the platform it runs on: a file built for another never loads here."""
    return f"_{kernel}_kernel.{sys.platform}-{platform.machine()}.so"


def forced() -> bool:
    """Whether the user asked for the interpreted models (AUV_COSIM_PURE_PYTHON=1)."""
    return os.environ.get(PURE_PYTHON, "") not in ("", "0")


def load(folder: str | Path, kernel: str) -> tuple[ctypes.PyDLL | None, str]:
    """(library, "") or (None, why not): the kernel ``kernel`` from ``folder``, loaded once per process."""
    if forced():
        return None, f"{PURE_PYTHON}={os.environ[PURE_PYTHON]} asks for the interpreted models"
    path = Path(folder) / library_name(kernel)
    if path not in _loaded:
        if not path.is_file():  # not remembered: a kernel installed later in the process is found then
            return None, f"no compiled {kernel} kernel {path.name} (built without a C compiler, or for another " \
                         "platform): the interpreted models run instead, with the same numbers"
        try:
            # called holding the GIL: a kernel runs for microseconds, releasing the GIL around it serves nothing
            _loaded[path] = ctypes.PyDLL(str(path)), ""
        except OSError as err:
            _loaded[path] = None, f"the compiled {kernel} kernel {path.name} does not load ({err}): the " \
                                  "interpreted models run instead, with the same numbers"
    return _loaded[path]


def framed(library: ctypes.PyDLL, name: str, **fields):
    """(call, frame): the kernel's C function ``name`` through its frame entry point (plant/ccode.py, frame).
    ``fields`` are its parameters' ctypes types in the C function's order (an array's address as ADDRESS); the
    caller sets them on ``frame`` by name, calls ``call()`` (0, or an error code) and reads ``frame.error_value``
    after an error. The fields that do not change from call to call are set once. An array argument is the
    address of an ``array('d')`` (:func:`address`): cheaper to fill and read than a ctypes array."""
    entry = getattr(library, f"{name}_frame")
    entry.argtypes, entry.restype = [ctypes.c_void_p], ctypes.c_int
    frame = type(f"{name}_frame", (ctypes.Structure,),
                 {"_fields_": [*fields.items(), ("error_value", ctypes.c_double)]})()
    return partial(entry, ctypes.addressof(frame)), frame


def address(values: array) -> int:
    """Where an ``array('d')``'s doubles are: valid while the array is not resized."""
    return values.buffer_info()[0]


ADDRESS = ctypes.c_void_p


class Sampled:
    """A source of ``SIZE`` doubles at a time t, written into the buffer ``out`` (its own, or an FMU's variable
    table): by the kernel function ``KERNEL`` through its frame where the kernel loads, bound to ``out``'s
    address once, else by the interpreter. A subclass gives ``load()`` (its kernel, or None and why not),
    ``fields()`` (the frame's parameters before ``t`` and ``out``: name -> (ctypes type, value)) and
    ``interpreted(t)``, and calls ``_start(out)`` when its arrays are made."""

    SIZE = 0
    KERNEL = ""

    def _start(self, out) -> None:
        self.out = array("d", [0.0] * self.SIZE) if out is None else out
        self._bind()

    def _bind(self) -> None:
        library, self.kernel_notice = self.load()
        self._kernel = None
        if library is not None:
            fields = self.fields()
            self._kernel, self._frame = framed(library, self.KERNEL, **{n: kind for n, (kind, _) in fields.items()},
                                               t=ctypes.c_double, out=ADDRESS)
            for name, (_, value) in fields.items():
                setattr(self._frame, name, value)
            self._frame.out = ctypes.addressof(ctypes.c_char.from_buffer(self.out))

    # pickling (FMU state): the kernel is bound again when restored, to its own buffer until rebound
    def __getstate__(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k not in ("_kernel", "_frame", "out")}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._start(None)

    def rebind(self, out) -> None:
        """Write into ``out`` from now on (a restored FMU state's table)."""
        self._start(out)

    def sample(self, t: float) -> None:
        """The values at time ``t`` into ``out``."""
        if self._kernel is not None:
            self._frame.t = t
            self._kernel()
        else:
            self.interpreted(t)
