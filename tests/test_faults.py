"""Nothing lost, nothing mixed, nothing silently wrong: campaigns, scenario files and outputs under faults."""

from __future__ import annotations

import csv
import hashlib
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cosim.cli import main

from .hosts import ROOT, namespaces_available
from .test_campaign import SMALL

# the campaign of tests/test_campaign.py, made shorter and renamed
CAMPAIGN = (SMALL.replace('name = "small"', 'name = "faults"').replace("seed = 3", "seed = 5")
            .replace("stop_time = 4.0", "stop_time = 1.0"))


@pytest.fixture(scope="module")
def fmu_dir(fmus):
    return next(iter(fmus.values())).parent


def cli(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cosim.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=ROOT)


def rows(path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def results(path) -> dict:
    """(sample, law) -> the row's values that a run determines (not its wall time)."""
    table = rows(path)
    keys = [(r["sample"], r["law"]) for r in table]
    assert len(keys) == len(set(keys)), "a run appears twice"
    return {(r["sample"], r["law"]): {k: v for k, v in r.items() if k != "wall_s"} for r in table}


def snapshot(folder: Path) -> dict:
    return {p.relative_to(folder): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def in_namespace(script: str) -> subprocess.CompletedProcess:
    ok, why = namespaces_available()
    if not ok:
        pytest.skip(f"mounting a tmpfs is not allowed here: {why}")
    return subprocess.run(["unshare", "--mount", "sh", "-c", "mount --make-rprivate /; " + script],
                          capture_output=True, text=True, cwd=ROOT)


# -- the durable store ---------------------------------------------------------------------------------
def test_a_full_disk_mid_campaign_loses_nothing_and_the_rerun_completes(fmu_dir, tmp_path):
    spec = tmp_path / "c.toml"
    spec.write_text(CAMPAIGN.replace("samples = 8", "samples = 32"))
    reference = cli("campaign", spec, "--serial", "--quiet", "--out", tmp_path / "reference", "--fmus", fmu_dir)
    assert reference.returncode == 0, reference.stderr
    expected = results(tmp_path / "reference" / "results.csv")
    py, disk = shlex.quote(sys.executable), tmp_path / "disk"
    run = f"{py} -m cosim.cli campaign {spec} --serial --out {disk}/c --fmus {fmu_dir}"
    for size in range(24, 160, 4):  # small enough that the disk fills after some runs, not before
        disk.mkdir(exist_ok=True)
        res = in_namespace(f"mount -t tmpfs -o size={size}k tmpfs {disk}; {run} --quiet; echo first=$?; "
                           f"mount -o remount,size=16m {disk}; {run}; echo second=$?; cp {disk}/c/results.csv "
                           f"{tmp_path}/after.csv")
        kept = re.search(r"(\d+) runs kept", res.stderr)
        if "first=1" in res.stdout and kept and 0 < int(kept.group(1)) < 64:
            break
    else:
        pytest.fail(f"no tmpfs size made the campaign run out of space midway: {res.stdout} {res.stderr[-500:]}")
    print(f"tmpfs of {size} KiB: {res.stderr.strip().splitlines()[0]}; the rerun kept {kept.group(1)} of 64 runs")
    assert "second=0" in res.stdout and "disk is full" in res.stderr, res.stderr
    assert results(tmp_path / "after.csv") == expected  # every row exactly once, the values of an uninterrupted run


def test_a_full_disk_during_a_run_leaves_no_csv_that_looks_whole(fmu_dir, tmp_path):
    py, disk = shlex.quote(sys.executable), tmp_path / "disk"
    disk.mkdir()
    run = f"{py} -m cosim.cli run --scenario s1_nominal --law RPD --stop 20 --quiet --out {disk}/r --fmus {fmu_dir}"
    res = in_namespace(f"mount -t tmpfs -o size=256k tmpfs {disk}; {run}; echo first=$?; ls -a {disk}/r/s1_nominal; "
                       f"cat {disk}/r/summary.json; mount -o remount,size=16m {disk}; {run}; echo second=$?; "
                       f"cp {disk}/r/s1_nominal/RPD.csv {tmp_path}/after.csv")
    print(res.stdout[-800:], res.stderr[-400:])
    assert "first=1" in res.stdout and "second=0" in res.stdout
    assert "RPD.csv" in res.stderr and "No space left on device" in res.stderr
    listing = res.stdout.split("first=1")[1].split("{")[0]
    assert "RPD.csv" not in listing and ".tmp" not in listing  # nothing half-written is left
    assert '"complete": false' in res.stdout
    assert len(rows(tmp_path / "after.csv")) == 401


def test_a_last_row_cut_in_half_is_dropped_and_the_rerun_has_every_row_once(fmu_dir, tmp_path):
    spec = tmp_path / "c.toml"
    spec.write_text(CAMPAIGN)
    out = tmp_path / "out"
    assert cli("campaign", spec, "--serial", "--quiet", "--out", out, "--fmus", fmu_dir).returncode == 0
    expected = results(out / "results.csv")
    text = (out / "results.csv").read_text()
    (out / "results.csv").write_text(text[: len(text) - len(text.splitlines()[-1]) // 2 - 1])
    res = cli("campaign", spec, "--serial", "--quiet", "--out", out, "--fmus", fmu_dir)
    assert res.returncode == 0, res.stderr
    assert results(out / "results.csv") == expected


@pytest.mark.parametrize("edit, changed", [
    (('scenario = "s1_nominal"', 'scenario = "s2_parametric"'), "scenario"),
    (("stop_time = 1.0", "stop_time = 2.0"), "scenario"),
    (('laws = ["PD", "RPD"]', 'laws = ["PD", "RPD", "PID"]'), "laws"),
    (("seed = 5", "seed = 6"), "seed"),
])
def test_an_edited_campaign_is_refused_and_nothing_in_the_folder_changes(fmu_dir, tmp_path, edit, changed):
    spec = tmp_path / "c.toml"
    spec.write_text(CAMPAIGN)
    out = tmp_path / "out"
    assert cli("campaign", spec, "--serial", "--quiet", "--out", out, "--fmus", fmu_dir).returncode == 0
    before = snapshot(out)
    spec.write_text(CAMPAIGN.replace(*edit))
    res = cli("campaign", spec, "--serial", "--quiet", "--out", out, "--fmus", fmu_dir)
    print(res.stderr.strip())
    assert res.returncode == 2 and f"changed since: {changed}" in res.stderr and "--restart" in res.stderr
    assert snapshot(out) == before
    assert cli("campaign", spec, "--serial", "--quiet", "--out", out, "--fmus", fmu_dir, "--restart").returncode == 0


def test_growing_a_campaign_keeps_its_first_rows_and_equals_one_run_from_scratch(fmu_dir, tmp_path):
    spec = tmp_path / "c.toml"
    spec.write_text(CAMPAIGN)
    out = tmp_path / "grown"
    assert cli("campaign", spec, "--serial", "--quiet", "--out", out, "--fmus", fmu_dir).returncode == 0
    first = {k: v for k, v in rows(out / "results.csv")[0].items()}
    res = cli("campaign", spec, "--samples", 16, "--serial", "--out", out, "--fmus", fmu_dir)
    assert res.returncode == 0 and "16 runs kept" in res.stderr and "16 to run" in res.stderr, res.stderr
    grown = rows(out / "results.csv")
    assert grown[0] == first  # wall time included: the row was kept, not run again
    scratch = cli("campaign", spec, "--samples", 16, "--serial", "--quiet", "--out", tmp_path / "scratch",
                  "--fmus", fmu_dir)
    assert scratch.returncode == 0
    assert results(out / "results.csv") == results(tmp_path / "scratch" / "results.csv")
    shrunk = cli("campaign", spec, "--samples", 4, "--serial", "--out", out, "--fmus", fmu_dir)
    assert shrunk.returncode == 0 and "0 to run" in shrunk.stderr
    assert len(rows(out / "results.csv")) == 8


# -- every bad input: exit 2 and one message naming the file, the field and the value -------------------
BAD_CAMPAIGNS = [
    (("samples = 8", 'samples = "8"'), "samples = '8'"),
    (("samples = 8", "samples = true"), "samples = True"),
    (("seed = 5", "seed = -1"), "seed = -1"),
    (('laws = ["PD", "RPD"]', "laws = 5"), "laws = 5"),
    (('metrics = ["rmse.z", "int.z"]', 'metrics = "rmse.z"'), "metrics = 'rmse.z'"),
    (('name = "faults"', 'name = "../../escape"'), "name = '../../escape'"),
    (('distribution = "uniform"\nlow = 0.0\nhigh = 18.0', 'distribution = "lognormal"\nmu = 1.0\nsigma = 0.5\n'
      'high = -2.0'), "high = -2.0"),
    (('distribution = "uniform"\nlow = 0.0\nhigh = 18.0', 'distribution = "choice"\nvalues = ["a", "b"]'),
     "values: 'a' is not a Real value"),
    (('distribution = "uniform"\nlow = 0.0\nhigh = 18.0', 'distribution = "uniform"\nlow = "0"\nhigh = 18.0'),
     "low = '0'"),
    (("stop_time = 1.0", "stop_time = 1.01"), "stop_time = 1 or 1.05"),
]


@pytest.mark.parametrize("edit, needle", BAD_CAMPAIGNS)
def test_a_bad_campaign_field_is_exit_2_with_its_name_and_value(fmu_dir, tmp_path, edit, needle):
    spec = tmp_path / "c.toml"
    spec.write_text(CAMPAIGN.replace(*edit))
    res = cli("campaign", spec, "--serial", "--out", tmp_path / "out", "--fmus", fmu_dir)
    print(res.stderr.strip())
    assert res.returncode == 2 and needle in res.stderr and str(spec) in res.stderr
    assert "Traceback" not in res.stderr and not (tmp_path / "out" / "results.csv").exists()


def test_parameters_that_are_not_tables_are_exit_2(fmu_dir, tmp_path):
    spec = tmp_path / "c.toml"
    spec.write_text(CAMPAIGN.split("[parameters")[0] + "parameters = 5\n")
    res = cli("campaign", spec, "--out", tmp_path / "out", "--fmus", fmu_dir)
    assert res.returncode == 2 and "parameters = 5" in res.stderr, res.stderr


SCENARIO = """
name = "faulty"
laws = ["RPD"]
stop_time = 1.0
step_size = 0.05
"""


@pytest.mark.parametrize("edit, needle", [
    (("step_size = 0.05", "step_size = 0.3"), "use stop_time = 0.9 or 1.2, or step_size = 0.25 or 0.2"),
    (("step_size = 0.05", "step_size = 5.0"), "does not divide stop_time = 1.0"),
    (('name = "faulty"', 'name = "../../escape"'), "name = '../../escape' must be a plain file name"),
    (('laws = ["RPD"]', 'laws = "RPD"'), "laws = 'RPD'"),
])
def test_a_bad_scenario_is_exit_2_and_writes_nothing(fmu_dir, tmp_path, edit, needle):
    spec = tmp_path / "s.toml"
    spec.write_text(SCENARIO.replace(*edit))
    res = cli("run", "--scenario", spec, "--out", tmp_path / "out", "--fmus", fmu_dir)
    print(res.stderr.strip())
    assert res.returncode == 2 and needle in res.stderr and str(spec) in res.stderr
    assert not (tmp_path / "out").exists() and not (tmp_path.parent / "escape").exists()


def test_a_stop_time_the_step_does_not_divide_is_refused_on_the_command_line(fmu_dir, tmp_path):
    res = cli("run", "--stop", "1.01", "--out", tmp_path / "out", "--fmus", fmu_dir)
    assert res.returncode == 2 and "--stop = 1 or 1.05" in res.stderr, res.stderr  # named as the user gave it


def test_an_fmu_that_is_not_a_zip_is_named(fmu_dir, tmp_path):
    broken = tmp_path / "fmus"
    shutil.copytree(fmu_dir, broken)
    (broken / "AuvPlant.fmu").write_text("not an FMU")
    res = cli("run", "--stop", "1", "--out", tmp_path / "out", "--fmus", broken)
    print(res.stderr.strip())
    assert res.returncode == 2 and "AuvPlant.fmu is not an FMU (not a zip archive)" in res.stderr


# -- outputs that cannot be written: exit 1, the path named -----------------------------------------
def test_an_out_that_is_a_file_is_exit_1_naming_it(fmu_dir, tmp_path):
    target = tmp_path / "a_file"
    target.write_text("x")
    res = cli("run", "--stop", "1", "--quiet", "--out", target, "--fmus", fmu_dir)
    print(res.stderr.strip())
    assert res.returncode == 1 and str(target) in res.stderr and "Traceback" not in res.stderr


def test_an_out_on_a_read_only_file_system_is_exit_1_naming_it(fmu_dir, tmp_path):
    folder = tmp_path / "ro"
    folder.mkdir()
    res = in_namespace(f"mount -t tmpfs -o ro tmpfs {folder}; {shlex.quote(sys.executable)} -m cosim.cli run "
                       f"--stop 1 --quiet --out {folder}/r --fmus {fmu_dir}; echo rc=$?")
    print(res.stderr.strip())
    assert "rc=1" in res.stdout and f"{folder}/r" in res.stderr and "Read-only file system" in res.stderr
    assert "Traceback" not in res.stderr


# -- generated input never gives a traceback --------------------------------------------------------
_values = st.one_of(st.integers(-3, 100), st.floats(allow_nan=True, allow_infinity=True), st.booleans(),
                    st.text(max_size=6), st.lists(st.integers(-1, 3), max_size=3))
_toml = {int: repr, float: lambda v: {"inf": "inf", "-inf": "-inf", "nan": "nan"}.get(repr(v), repr(v)),
         bool: lambda v: "true" if v else "false", str: lambda v: '"' + v.replace("\\", "").replace('"', "") + '"',
         list: lambda v: "[" + ", ".join(map(repr, v)) + "]"}


def _line(key, value) -> str:
    return f"{key} = {_toml[type(value)](value)}"


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(kind=st.sampled_from(["scenario", "campaign"]),
       fields=st.dictionaries(st.sampled_from(["name", "laws", "stop_time", "step_size", "samples", "seed",
                                               "method", "metrics", "scenario", "title"]), _values, max_size=5),
       spec=st.dictionaries(st.sampled_from(["distribution", "low", "high", "mean", "std", "mu", "sigma",
                                             "values"]), _values, max_size=4))
def test_generated_files_give_exit_0_1_or_2_and_never_a_traceback(fmu_dir, tmp_path_factory, capsys, kind, fields,
                                                                    spec):
    folder = tmp_path_factory.mktemp("generated")
    base = {"scenario": {"name": "g", "laws": ["RPD"], "stop_time": 0.1, "step_size": 0.05},
            "campaign": {"name": "g", "scenario": "s1_nominal", "samples": 1, "stop_time": 0.1}}[kind]
    merged = {**base, **fields}
    text = "\n".join(_line(k, v) for k, v in merged.items()) + "\n"
    if kind == "campaign":
        text += '\n[parameters."plant.floater.B"]\n' + "\n".join(_line(k, v) for k, v in spec.items()) + "\n"
    path = folder / f"{kind}.toml"
    path.write_text(text)
    args = (["run", "--scenario", str(path)] if kind == "scenario" else ["campaign", str(path), "--serial"])
    code = main(args + ["--out", str(folder / "out"), "--fmus", str(fmu_dir), "--quiet"])
    err = capsys.readouterr().err
    assert code in (0, 1, 2) and "Traceback" not in err, (text, err)


def test_the_example_campaign_files_are_valid(fmu_dir):
    from cosim.studies.campaign import check_parameters, load_campaign

    for example in sorted((ROOT / "examples").glob("*.toml")):
        if "parameters" in example.read_text() and "scenario =" in example.read_text():
            check_parameters(load_campaign(example), fmu_dir)

