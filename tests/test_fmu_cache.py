"""The cache of extracted FMUs (cosim/fmu.py): an FMU is extracted and its description parsed once per
content on a machine; a fresh process finds both; an edited FMU is a new entry; nothing half-made is ever an
entry; old entries go, recently used ones stay."""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import time
import zipfile

import pytest

import cosim.fmu as fmu_module
from cosim.fmu import CACHE_ENV, FmuInstance, cache_folder

LOAD = """
import sys
from cosim.fmu import FmuInstance
with FmuInstance(sys.argv[1], "plant") as plant:
    plant.do_step(0.05)
    print(plant.get(["eta.z"]).tolist())
"""


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """An empty cache, and this process as a fresh one (nothing extracted or parsed yet)."""
    folder = tmp_path / "cache"
    monkeypatch.setenv(CACHE_ENV, str(folder))
    monkeypatch.setattr(fmu_module, "_EXTRACTED", {})
    monkeypatch.setattr(fmu_module, "_DESCRIPTIONS", {})
    return folder


def _forget(monkeypatch) -> None:
    """What a new process knows: nothing but the cache on disk."""
    monkeypatch.setattr(fmu_module, "_EXTRACTED", {})
    monkeypatch.setattr(fmu_module, "_DESCRIPTIONS", {})


def _refuse(*args, **kwargs):
    raise AssertionError("extracted or parsed again")


def _entries(folder):
    return sorted(p.name for p in folder.iterdir())


def test_a_fresh_process_loads_from_the_cache_without_unzipping_or_parsing(fmus, cache, monkeypatch):
    with FmuInstance(fmus["AuvPlant"], "plant") as plant:
        plant.do_step(0.05)
        z = plant.get(["eta.z"]).tolist()
    [entry] = _entries(cache)
    assert (cache / entry / "modelDescription.xml").exists() and not (cache / entry / "documentation").exists()
    pickled = f"modelDescription.fmpy-{fmu_module.fmpy.__version__}.pickle"
    assert [p.name for p in (cache / entry).glob("*.pickle")] == [pickled]
    _forget(monkeypatch)
    monkeypatch.setattr(fmu_module, "extract", _refuse)
    monkeypatch.setattr(fmu_module, "read_model_description", _refuse)
    with FmuInstance(fmus["AuvPlant"], "plant") as again:
        again.do_step(0.05)
        assert again.get(["eta.z"]).tolist() == z
    assert _entries(cache) == [entry]


def test_each_fmu_has_its_entry_named_by_its_sha256_under_a_cache_folder_made_as_needed(fmus, tmp_path,
                                                                                        monkeypatch):
    _forget(monkeypatch)
    deep = tmp_path / "not" / "yet" / "there"
    monkeypatch.setenv(CACHE_ENV, str(deep))
    with FmuInstance(fmus["AuvPlant"], "plant") as plant, FmuInstance(fmus["Trajectory"], "trajectory") as ref:
        assert "eta.z" in plant.variables and "eta_d.z" in ref.variables and "eta.z" not in ref.variables
    assert _entries(deep) == sorted(hashlib.sha256(fmus[n].read_bytes()).hexdigest()[:32]
                                    for n in ("AuvPlant", "Trajectory"))


def test_processes_of_their_own_share_one_entry(fmus, cache):
    """Two processes, one after the other, as a campaign's workers: the second finds the first's entry."""
    env = {**os.environ, CACHE_ENV: str(cache)}
    first = subprocess.run([sys.executable, "-c", LOAD, str(fmus["AuvPlant"])], env=env, capture_output=True,
                           text=True, check=True)
    [entry] = _entries(cache)
    stamp = (cache / entry / "modelDescription.xml").stat().st_mtime_ns
    second = subprocess.run([sys.executable, "-c", LOAD, str(fmus["AuvPlant"])], env=env, capture_output=True,
                            text=True, check=True)
    assert second.stdout == first.stdout and _entries(cache) == [entry]
    assert (cache / entry / "modelDescription.xml").stat().st_mtime_ns == stamp  # not extracted again


def test_an_edited_fmu_is_another_entry_and_a_stale_description_is_parsed_again(fmus, cache, tmp_path,
                                                                                 monkeypatch):
    copy = tmp_path / "AuvPlant.fmu"
    shutil.copy(fmus["AuvPlant"], copy)
    with FmuInstance(copy, "plant"):
        pass
    [entry] = _entries(cache)
    pickled = next((cache / entry).glob("*.pickle"))
    pickled.write_bytes(b"written by another fmpy")
    _forget(monkeypatch)
    with FmuInstance(copy, "plant") as plant:
        assert plant.variables["eta.z"].causality == "output"
    assert pickled.read_bytes() != b"written by another fmpy"  # parsed and written again
    with zipfile.ZipFile(copy, "a") as z:  # the same FMU with one more file: other content
        z.writestr("documentation/note.txt", "edited")
    _forget(monkeypatch)
    with FmuInstance(copy, "plant"):
        pass
    assert len(_entries(cache)) == 2


def test_an_extraction_that_fails_leaves_no_entry_and_no_staging(fmus, cache, monkeypatch):
    def half(path, unzipdir, include):
        staging = fmu_module.Path(unzipdir)
        # in the cache (published by a rename within one file system), hidden from a listing of its entries
        assert staging.parent == cache and staging.name.startswith(".extracting-")
        (staging / "modelDescription.xml").write_text("<half")
        raise OSError("disk full")

    monkeypatch.setattr(fmu_module, "extract", half)
    with pytest.raises(fmu_module.FmuError, match="could not be extracted into .*: disk full"):
        FmuInstance(fmus["AuvPlant"], "plant")
    assert _entries(cache) == []
    monkeypatch.undo()


def test_an_entry_published_meanwhile_by_another_process_is_used_and_the_staging_removed(fmus, cache,
                                                                                          monkeypatch):
    rename = os.rename

    def beaten(staging, folder):
        shutil.copytree(staging, folder)  # the other process's entry, whole
        (fmu_module.Path(folder) / "theirs").touch()
        rename(staging, folder)  # raises: the folder is there and not empty

    monkeypatch.setattr(fmu_module.os, "rename", beaten)
    with FmuInstance(fmus["Disturbance"], "disturbance") as pushes:
        pushes.do_step(0.05)
    [entry] = _entries(cache)
    assert (cache / entry / "theirs").exists()


def test_a_failed_publication_without_an_entry_is_raised(fmus, cache, monkeypatch):
    def refused(staging, folder):
        raise PermissionError("read-only cache")

    monkeypatch.setattr(fmu_module.os, "rename", refused)
    with pytest.raises(fmu_module.FmuError, match=f"could not be extracted into {cache}: read-only cache"):
        FmuInstance(fmus["Disturbance"], "disturbance")
    assert _entries(cache) == []


def test_entries_beyond_the_kept_number_go_once_unused_for_an_hour(fmus, cache, monkeypatch):
    monkeypatch.setattr(fmu_module, "KEEP", 1)
    cache.mkdir()
    now = time.time()
    for name, idle in [("old1", 7200), ("old2", 7300), ("recent", 600), (".extracting-dead", 9000)]:
        (cache / name).mkdir()
        os.utime(cache / name, (now - idle, now - idle))
    with FmuInstance(fmus["Trajectory"], "trajectory"):
        pass
    # kept: the new entry (the one most recently used) and, beyond KEEP, 'recent': used within the hour
    kept = _entries(cache)
    assert "recent" in kept and "old1" not in kept and "old2" not in kept and ".extracting-dead" not in kept
    assert len(kept) == 2


def test_the_cache_is_the_users_unless_told(monkeypatch, tmp_path):
    monkeypatch.delenv(CACHE_ENV, raising=False)
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert cache_folder() == tmp_path / "home" / ".cache" / "auv-cosim" / "fmus"
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert cache_folder() == tmp_path / "auv-cosim" / "fmus"
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "elsewhere"))
    assert cache_folder() == tmp_path / "elsewhere"
