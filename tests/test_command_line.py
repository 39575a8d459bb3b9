"""The command line's own surface: help on every argument, export writing only what it was asked, the scenario
listing, a quiet libcosim, and every SSD we write loadable by libcosim."""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from cosim.cli import main, parser
from cosim.errors import CosimWarning
from cosim.scenario import SCENARIO_DIR, build_system, load_scenario, parse_scenario, write_system
from cosim.ssp import Component, System, read_ssd, write_ssd


@pytest.fixture(scope="module")
def fmu_dir(fmus):
    return next(iter(fmus.values())).parent


def test_every_argument_of_every_command_has_help():
    commands = next(a for a in parser()._actions if isinstance(a, argparse._SubParsersAction))
    missing = [f"{name} {action.dest}" for name, sub in commands.choices.items() for action in sub._actions
               if not isinstance(action, argparse._HelpAction) and not action.help]
    assert not missing, missing
    said = {c.dest: c.help for c in commands._choices_actions}
    assert "Tables 2-5" in said["paper"] and said["scenarios"]


def test_export_takes_one_law_writes_only_the_archive_and_refuses_what_it_does_not_write(fmu_dir, tmp_path, capsys):
    assert main(["export", "--law", "PD,RPD", "--out", str(tmp_path / "x.ssp"), "--fmus", str(fmu_dir)]) == 2
    assert "--law PD,RPD: export takes exactly one law" in capsys.readouterr().err
    assert main(["export", "--out", str(tmp_path / "x.zip"), "--fmus", str(fmu_dir)]) == 2
    assert "export writes a .ssd (the system, its FMUs by relative path) or a .ssp" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []
    assert main(["export", "--law", "PD", "--out", str(tmp_path / "out" / "x.ssp"), "--fmus", str(fmu_dir)]) == 0
    assert [p.name for p in (tmp_path / "out").iterdir()] == ["x.ssp"]  # no x/SystemStructure.ssd beside it
    with zipfile.ZipFile(tmp_path / "out" / "x.ssp") as z:
        assert "SystemStructure.ssd" in z.namelist() and "resources/StaController.fmu" in z.namelist()


def test_the_scenarios_are_listed_by_name_and_title(capsys):
    assert main(["scenarios"]) == 0
    listing = capsys.readouterr().out
    for path in SCENARIO_DIR.glob("*.toml"):
        scenario = load_scenario(path)
        assert re.search(rf"^{scenario.name} +{re.escape(scenario.title)}", listing, re.M), listing


LIBCOSIM = """
import sys
from cosim.libcosim import run_with_libcosim
run_with_libcosim(sys.argv[1], 1.0, log_level=sys.argv[2])
"""


def test_libcosim_is_quiet_unless_asked(fmu_dir, tmp_path):
    scenario = load_scenario("s1_nominal")
    scenario.stop_time = 1.0
    ssd = write_system(build_system(scenario, "RPD", fmu_dir), tmp_path / "s1.ssd")
    lines = {}
    for level in ("WARNING", "DEBUG"):
        res = subprocess.run([sys.executable, "-c", LIBCOSIM, str(ssd), level], capture_output=True, text=True)
        assert res.returncode == 0, res.stderr[-2000:]
        lines[level] = len((res.stdout + res.stderr).splitlines())  # libcosim logs to stdout
    print(f"libcosim's log lines over 1 s: {lines}")
    assert lines["WARNING"] == 0 and lines["DEBUG"] > 50


def test_every_ssd_we_write_loads_in_libcosim_and_one_libcosim_refuses_is_warned_of(fmu_dir, tmp_path):
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    log_output_level(CosimLogLevel.WARNING)
    scheduled = parse_scenario('name = "s"\nstop_time = 2.0\n[[changes]]\nat = 1.0\n[changes.controller]\n'
                               '"Kp.z" = 200.0\n', tmp_path / "s.toml")
    written = [write_system(build_system(scheduled, "RPD", fmu_dir, algorithm="gauss-seidel"), tmp_path / "gs.ssd")]
    assert main(["export", "--out", str(tmp_path / "e.ssd"), "--fmus", str(fmu_dir)]) == 0
    written.append(tmp_path / "e.ssd")
    assert main(["export", "--out", str(tmp_path / "e.ssp"), "--fmus", str(fmu_dir)]) == 0
    written.append(tmp_path / "e.ssp")
    # a component with nothing connected and nothing bound gets an empty ssd:Connectors
    alone = System("alone", [Component("disturbance", str(fmu_dir / "Disturbance.fmu"))], [], stop_time=1.0)
    written.append(write_ssd(alone, tmp_path / "alone.ssd"))
    assert "<ssd:Connectors />" in (tmp_path / "alone.ssd").read_text()
    for ssd in written:
        assert CosimExecution.from_ssp_file(str(ssd), 50_000_000) is not None, ssd
    bare = tmp_path / "bare.ssd"  # as a hand-written SSD may be: connections, no connector declared
    bare.write_text(re.sub(r"<ssd:Connectors>.*?</ssd:Connectors>", "", Path(written[1]).read_text(), flags=re.S))
    with pytest.raises(AssertionError, match="Unable to create execution"):
        CosimExecution.from_ssp_file(str(bare), 50_000_000)
    with pytest.warns(CosimWarning, match=r"bare.ssd: 84 connection ends are not declared as ssd:Connector of their "
                      r"component \(controller.eta.phi, controller.eta.psi, controller.eta.theta ...\): our master "
                      r"runs it, libcosim and ecos refuse it"):
        read_ssd(bare)


def test_run_takes_a_system_file_as_it_is_and_says_why_a_file_it_cannot_run_is_not_one(fmu_dir, tmp_path):
    def cli(*args):
        return subprocess.run([sys.executable, "-m", "cosim.cli", *map(str, args)], capture_output=True, text=True)

    ssd = tmp_path / "s1_pd.ssd"
    assert main(["export", "--law", "PD", "--algorithm", "gauss-seidel", "--out", str(ssd),
                 "--fmus", str(fmu_dir)]) == 0
    res = cli("run", ssd, "--stop", 2.0, "--out", tmp_path / "out", "--quiet")
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith("PD: RMSE z ") and "auv-cosim: warning" not in res.stderr
    entry = json.loads((tmp_path / "out" / "summary.json").read_text())["s1_nominal_PD"]["PD"]
    assert entry["algorithm"] == "gauss-seidel" and entry["stop_time"] == 2.0  # the coupling the file records
    assert (tmp_path / "out" / "s1_nominal_PD" / "PD.csv").exists()
    notes = tmp_path / "notes.json"
    notes.write_text("{}")
    (tmp_path / "broken.ssp").write_text("not a zip")
    (tmp_path / "folder.ssd").mkdir()
    for target, said in ((notes, "not a scenario: a scenario is a .toml file, a system a .ssd or .ssp file"),
                         (tmp_path / "broken.ssp", "not a zip archive, so not an .ssp file"),
                         (tmp_path / "folder.ssd", "the system file cannot be read: Is a directory")):
        res = cli("run", "--scenario", target, "--out", tmp_path / "none")
        assert res.returncode == 2 and f"auv-cosim: error: {target}: {said}" in res.stderr, res.stderr


def test_run_and_paper_default_to_the_one_coupling_the_help_states():
    """One default for both, the paper's loop: a one-off run reproduces a table's cell (the numbers are
    compared in test_master.py::test_paper_reproduction_end_to_end)."""
    commands = next(a for a in parser()._actions if isinstance(a, argparse._SubParsersAction)).choices
    for name in ("run", "paper"):
        algorithm = next(a for a in commands[name]._actions if a.dest == "algorithm")
        assert algorithm.help.startswith("coupling scheme (default gauss-seidel, the paper's loop"), algorithm.help


def test_a_bad_stop_names_stop_not_the_scenario_file(fmu_dir, capsys):
    assert main(["run", "--scenario", "s2_parametric", "--stop", "-5", "--fmus", str(fmu_dir)]) == 2
    err = capsys.readouterr().err
    assert err == "auv-cosim: error: --stop = -5.0 must be a positive number\n", err
    assert main(["run", "--scenario", "s2_parametric", "--stop", "1.03", "--fmus", str(fmu_dir)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("auv-cosim: error: step_size = 0.05 does not divide --stop = 1.03 (20.6 steps): use "
                          "--stop = 1 or 1.05") and "s2_parametric.toml" not in err, err


def test_every_error_has_the_one_prefix_and_a_missing_fmu_folder_is_not_built(tmp_path, capsys):
    assert main(["validate", str(tmp_path / "nope.fmu")]) == 2
    assert capsys.readouterr().err == f"auv-cosim: error: {tmp_path / 'nope.fmu'}: no such file\n"
    typo = tmp_path / "fmsu"
    assert main(["run", "--fmus", str(typo), "--stop", "1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"auv-cosim: error: --fmus {typo}: no such folder; build the FMUs there with 'auv-cosim "
                          f"build --out {typo}'"), err
    assert not typo.exists()  # nothing was built into the mistyped folder


def test_validate_says_a_stock_pythonfmu_message_is_the_exporters_gap_and_the_fmu_runs(tmp_path, capsys):
    from pythonfmu import FmuBuilder

    FmuBuilder.build_FMU(Path(__file__).resolve().parent.parent / "examples" / "foreign_vehicle" / "vehicle.py",
                         dest=tmp_path)
    fmu = tmp_path / "ForeignVehicle.fmu"
    assert main(["validate", str(fmu)]) == 1  # fmpy's verdict stands
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith(f"{fmu}: ModelStructure/InitialUnknowns does not contain the expected set"), out
    assert re.fullmatch(rf"{re.escape(str(fmu))}: that is a known gap of PythonFMU [0-9.]+'s exporter, not of your "
                        r"model: it writes no InitialUnknowns; the FMU still runs \(.*\)", out[1]), out
