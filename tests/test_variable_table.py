"""The variable table of our FMUs (fmus/table.py, Values) as the model and the loader shim see it."""

from __future__ import annotations

import ctypes
import ctypes.util
import shutil
import zipfile
from pathlib import Path

import pytest

from cosim.fmu import FmuInstance
from fmus.table import Values

ROWS = [("a", "Real", "input"), ("b", "Real", "input"), ("c", "Real", "output"), ("n", "Integer", "parameter"),
        ("on", "Boolean", "parameter"), ("k", "Real", "parameter"), ("time", "Real", "independent")]


def codes(values: Values) -> list[int]:
    return list(values._access)


def test_values_read_back_by_kind_and_sets_in_order_whether_contiguous_or_not():
    v = Values(ROWS)
    v.write(["a", "b", "c"], [1.5, -2, True])  # a contiguous span of Reals: ints and bools become floats
    assert v.read(["a", "b", "c"]) == [1.5, -2.0, 1.0] and all(type(x) is float for x in v.read(["a", "b", "c"]))
    v.write(("c", "a"), (3.25, 0.5))
    assert v.read(("a", "c")) == [0.5, 3.25]
    v.write(["n", "on", "k"], [7, 1, 0.125])  # mixed kinds: each read back as its kind
    assert v.read(["n", "on", "k"]) == [7, True, 0.125]
    assert [type(x) for x in v.read(["n", "on", "k"])] == [int, bool, float]
    v["on"] = False
    assert v["on"] is False and v["n"] == 7 and dict(v) == {"a": 0.5, "b": -2.0, "c": 3.25, "n": 7, "on": False,
                                                           "k": 0.125, "time": 0.0}
    v.write(iter(["a", "b"]), (x for x in (9.0, 8.0)))  # any iterables, spans or not
    assert v.read(iter(["a", "b"])) == [9.0, 8.0]
    v.write(iter(["b", "n"]), (x for x in (4.0, 5)))
    assert v.read(iter(["n", "b"])) == [5, 4.0]


def test_values_refuse_what_a_model_may_not_do():
    v = Values(ROWS)
    with pytest.raises(KeyError):
        v["nope"] = 1.0
    with pytest.raises(KeyError):
        v.read(["a", "nope"])
    with pytest.raises(TypeError, match="^an FMU's variables cannot be removed$"):
        del v["a"]
    with pytest.raises(ValueError):
        v.write(["a", "b"], [1.0])  # a contiguous span
    with pytest.raises(ValueError):
        v.write(["b", "a"], [1.0, 2.0, 3.0])  # and not
    assert len(v) == len(ROWS) and list(v) == [name for name, _, _ in ROWS]


def test_contiguous_reals_are_one_slice_of_the_table_and_anything_else_goes_name_by_name():
    v = Values(ROWS)
    assert [v._span(names) for names in (("a",), ("a", "b", "c"), ("b", "c"), ("k", "time"))] == \
        [(0, 1), (0, 3), (1, 3), (5, 7)]
    assert [v._span(names) for names in (("b", "a"), ("a", "c"), ("c", "n"), ("n",), ("on",), ())] == [None] * 6


def test_the_access_codes_give_the_kind_and_what_the_shim_may_set_in_each_phase():
    v = Values(ROWS)  # the codes of fmus/loader.h: Real 1, Integer 2, Boolean 3, +4 where the shim may set it
    assert codes(v) == [5, 5, 1, 6, 7, 5, 1]
    v.allow_sets(initialised=True)  # inputs only: a parameter set now is Python's to refuse or to mark
    assert codes(v) == [5, 5, 1, 2, 3, 1, 1]
    v.allow_sets(initialised=False)
    assert codes(v) == [5, 5, 1, 6, 7, 5, 1]


def mapped(path) -> bool:
    return any(line.endswith(str(path)) for line in Path("/proc/self/maps").read_text().splitlines())


def test_without_the_shim_creating_the_instance_the_values_are_python_s_own(fmus, tmp_path):
    assert not Values(ROWS).shared
    assert not Values(ROWS, str(tmp_path / "absent.so")).shared
    assert not Values(ROWS, ctypes.util.find_library("m")).shared  # loaded, but no shim: no table to take
    with zipfile.ZipFile(fmus["Disturbance"]) as fmu:
        shim = Path(fmu.extract("binaries/linux64/Disturbance.so", tmp_path))
    assert not Values(ROWS, str(shim)).shared and not mapped(shim)  # a shim not loaded is never loaded


def test_an_instance_leaves_its_fmu_s_binary_to_the_host_to_unload(fmus, tmp_path):
    own = shutil.copy(fmus["Disturbance"], tmp_path / "Disturbance.fmu")
    with zipfile.ZipFile(own, "a") as z:  # content of its own, so extracted apart: no other instance keeps its binary
        z.writestr("documentation/own.txt", str(tmp_path))
    with FmuInstance(own, "unloaded") as inst:
        inst.do_step(0.05)
        shim = next(Path(inst._dir).rglob("Disturbance.so"))
        assert mapped(shim)
    assert not mapped(shim)
