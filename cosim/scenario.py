"""Scenarios as data (TOML) and the default system they parameterise.

A scenario names the laws to compare, the horizon, the step, parameter values per component
(``plant``, ``controller``, ``trajectory``, ``disturbance``) and, in ``[fmus]``, the FMU of any
component that is not ours (``plant = "MyVehicle.fmu"``, relative to the scenario file). With a law
it becomes an SSP system: the four FMUs, connected by the interface's names, and the scenario's
values as parameter bindings.
"""

from __future__ import annotations

import math
import re
import sys
import warnings
import zipfile
from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path

from fmpy import read_model_description

from controller.laws import LAWS
from plant.parameters import parameter_set

from .errors import CosimError, CosimWarning
from .fmu import kind
from .master import COMMAND_DELAY
from .ssp import Change, Component, Connection, SspError, System, relative_source, write_ssd

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

SCENARIO_DIR = Path(__file__).parent / "scenarios"
PAPER_SCENARIOS = ("s1_nominal", "s2_parametric", "s3_payload", "s4_pushes")
# component name -> FMU model; the order is the Gauss-Seidel order: controller before plant, and the
# sources last so that the controller and plant see the references and pushes of the same instant.
COMPONENTS = {"controller": "StaController", "plant": "AuvPlant", "trajectory": "Trajectory",
              "disturbance": "Disturbance"}
DOFS = ("x", "y", "z", "phi", "theta", "psi")
NU = ("u", "v", "w", "p", "q", "r")
FORCES = ("X", "Y", "Z", "K", "M", "N")
KEYS = {"name", "title", "vehicle", "laws", "stop_time", "step_size", "parameters", "fmus", "changes"}


class ScenarioError(CosimError, ValueError):
    """A scenario file is missing or wrong; the message names the file and the field."""


PLAIN_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]*")


def check_name(name) -> str:
    """A name that becomes a file or folder name: letters, digits and ``_.+-``, no path."""
    if not (isinstance(name, str) and PLAIN_NAME.fullmatch(name) and ".." not in name):
        raise ScenarioError(f"name = {name!r} must be a plain file name (letters, digits, '_', '.', '+', '-'; "
                            "no '/' or '..')")
    return name


def check_horizon(stop_time: float, step_size: float, stop_name: str = "stop_time") -> int:
    """The number of steps, if ``step_size`` divides ``stop_time`` to 1e-9 relative; else a ScenarioError
    that says which values would, calling the stop time ``stop_name`` (``--stop`` on the command line)."""
    for key, value in ((stop_name, stop_time), ("step_size", step_size)):
        if not (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
                and value > 0):
            raise ScenarioError(f"{key} = {value!r} must be a positive number")
    ratio = stop_time / step_size
    steps = round(ratio)
    if steps >= 1 and abs(steps * step_size - stop_time) <= 1e-9 * stop_time:
        return steps
    below, above = math.floor(ratio), math.ceil(ratio)
    stops = [f"{k * step_size:g}" for k in (below, above) if k >= 1]
    steps_ = [f"{stop_time / k:g}" for k in (above, above + 1)]
    raise ScenarioError(f"step_size = {step_size!r} does not divide {stop_name} = {stop_time!r} "
                        f"({ratio:.6g} steps): use {stop_name} = {' or '.join(stops)}, or step_size = "
                        f"{' or '.join(steps_)}")


@dataclass
class Scenario:
    name: str
    title: str = ""
    laws: list[str] = field(default_factory=lambda: ["PD", "PID", "RPD"])
    stop_time: float = 70.0
    step_size: float = 0.05
    parameters: dict[str, dict] = field(default_factory=dict)
    source: str = "<memory>"
    vehicle: str | None = None  # a parameter set (plant/vehicles) for the plant; [parameters.plant] overrides it
    fmus: dict[str, str] = field(default_factory=dict)  # component -> an FMU file of its own, instead of ours
    # [[changes]]: at = t, then [changes.<component>] values set between steps, before the step from t
    changes: list[dict] = field(default_factory=list)

    def plant_values(self) -> dict:
        """The plant's parameters: the vehicle's parameter set, then the scenario's own values."""
        values = {}
        if self.vehicle:
            path = Path(self.vehicle)
            if path.suffix == ".json" and not path.is_absolute() and self.source != "<memory>":
                path = Path(self.source).parent / path
            try:
                values.update(parameter_set(path if path.suffix else self.vehicle))
            except (FileNotFoundError, ValueError) as err:
                raise ScenarioError(f"{self.source}: vehicle: {err}") from None
        values.update(self.parameters.get("plant", {}))
        return values

    def validate(self) -> Scenario:
        where = self.source
        try:
            check_name(self.name)
            check_horizon(self.stop_time, self.step_size)
        except ScenarioError as err:
            raise ScenarioError(f"{where}: {err}") from None
        if not (isinstance(self.laws, list) and all(isinstance(law, str) for law in self.laws)):
            raise ScenarioError(f"{where}: laws = {self.laws!r} must be a list of law names")
        for law in self.laws:
            if law not in LAWS:
                raise ScenarioError(f"{where}: laws: unknown law {law!r}; known laws: {', '.join(LAWS)}")
        if not self.laws:
            raise ScenarioError(f"{where}: laws: at least one law is needed")
        if self.vehicle is not None and not isinstance(self.vehicle, str):
            raise ScenarioError(f"{where}: vehicle = {self.vehicle!r} must be a parameter set's name or JSON file")
        for table, names in (("parameters", self.parameters), ("fmus", self.fmus)):
            unknown = set(names) - set(COMPONENTS)
            if unknown:
                raise ScenarioError(f"{where}: {table}: unknown component {sorted(unknown)}; "
                                    f"components are {', '.join(COMPONENTS)}")
        for comp, file in self.fmus.items():
            if not isinstance(file, str):
                raise ScenarioError(f"{where}: fmus.{comp} = {file!r} must be the FMU's file name")
        for i, change in enumerate(self.changes, start=1):
            at = change.get("at") if isinstance(change, dict) else None
            if not (isinstance(at, (int, float)) and not isinstance(at, bool) and 0 <= at < self.stop_time):
                raise ScenarioError(f"{where}: changes[{i}].at = {at!r} must be a time in [0, stop_time = "
                                    f"{self.stop_time!r})")
            unknown = set(change) - {"at"} - set(COMPONENTS)
            if unknown or not all(isinstance(change[c], dict) for c in set(change) - {"at"}):
                raise ScenarioError(f"{where}: changes[{i}]: besides 'at', tables [changes.<component>] of "
                                    f"{', '.join(COMPONENTS)}; got {sorted(set(change) - {'at'})}")
        return self

    def fmu_files(self, fmu_dir: Path) -> dict[str, Path]:
        """Each component's FMU: the scenario's own (relative to its file) or ours in ``fmu_dir``."""
        base = Path(self.source).parent if self.source != "<memory>" else Path.cwd()
        files = {c: (base / self.fmus[c]).resolve() if c in self.fmus else fmu_dir / f"{m}.fmu"
                 for c, m in COMPONENTS.items()}
        for comp, path in files.items():
            if path.exists():
                continue
            if comp in self.fmus:
                raise ScenarioError(f"{self.source}: fmus.{comp} = {self.fmus[comp]!r}: no such file {path}")
            raise ScenarioError(f"FMU for {comp!r} not found at {path}; run 'auv-cosim build' first")
        return files


def read_toml(path: Path, fields: set, required: tuple, error: type[ValueError], text: str | None = None) -> dict:
    """A TOML file's tables (or ``text``, named ``path`` in messages), its fields checked against
    ``fields`` and ``required``."""
    try:
        data = tomllib.loads(path.read_text() if text is None else text)
    except tomllib.TOMLDecodeError as err:
        raise error(f"{path}: not valid TOML ({err})") from None
    unknown = set(data) - fields
    if unknown:
        raise error(f"{path}: unknown field {sorted(unknown)}; fields are {sorted(fields)}")
    for key in required:
        if key not in data:
            raise error(f"{path}: the field {key!r} is missing")
    return data


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A scenario by name (``s2_parametric``, from cosim/scenarios) or from a TOML file."""
    path = Path(name_or_path)
    if path.suffix != ".toml" and path.is_file():
        raise ScenarioError(f"{path}: not a scenario: a scenario is a .toml file, a system a .ssd or .ssp file")
    if path.suffix != ".toml":
        path = SCENARIO_DIR / f"{name_or_path}.toml"
    if not path.exists():
        known = ", ".join(sorted(p.stem for p in SCENARIO_DIR.glob("*.toml")))
        raise ScenarioError(f"no scenario {str(name_or_path)!r}: not a file, nor one of {known}")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as err:
        reason = getattr(err, "strerror", None) or err
        raise ScenarioError(f"{path}: the scenario file cannot be read: {reason}") from None
    return parse_scenario(text, path)


def parse_scenario(text: str, path: str | Path = "<text>") -> Scenario:
    """A scenario from TOML text; ``path`` names it in messages and anchors relative vehicle files."""
    path = Path(path)
    data = read_toml(path, KEYS, ("name",), ScenarioError, text)
    params = data.get("parameters", {})
    if not isinstance(params, dict) or not all(isinstance(v, dict) for v in params.values()):
        raise ScenarioError(f"{path}: 'parameters' must be tables [parameters.<component>]")
    changes = data.get("changes", [])
    if not isinstance(changes, list):
        raise ScenarioError(f"{path}: 'changes' must be an array of tables [[changes]] with 'at' = a time")
    fmus = data.get("fmus", {})
    if not isinstance(fmus, dict):
        raise ScenarioError(f"{path}: 'fmus' must be a table [fmus] of component = \"file.fmu\"")
    laws = data.get("laws", ["PD", "PID", "RPD"])
    return Scenario(
        name=data["name"], title=str(data.get("title", "")), vehicle=data.get("vehicle"),
        laws=list(laws) if isinstance(laws, list) else laws,
        stop_time=data.get("stop_time", 70.0), step_size=data.get("step_size", 0.05),
        parameters={k: dict(v) for k, v in params.items()}, fmus=dict(fmus), changes=list(changes),
        source=str(path),
    ).validate()


def dump_scenario(scenario: Scenario) -> str:
    """TOML text that :func:`load_scenario` reads back to the same scenario."""
    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (int, float)):
            return repr(v)
        return '"' + str(v).replace("\\", "\\\\").replace('"', '\\"') + '"'

    lines = [f"name = {value(scenario.name)}", f"title = {value(scenario.title)}"]
    if scenario.vehicle:
        lines.append(f"vehicle = {value(scenario.vehicle)}")
    lines += ["laws = [" + ", ".join(value(law) for law in scenario.laws) + "]",
              f"stop_time = {value(scenario.stop_time)}", f"step_size = {value(scenario.step_size)}"]
    if scenario.fmus:  # anchored where the text goes: a campaign's worker has no scenario file
        base = Path(scenario.source).parent if scenario.source != "<memory>" else Path.cwd()
        lines += ["", "[fmus]"] + [f"{c} = {value(str((base / f).resolve()))}" for c, f in scenario.fmus.items()]
    for component, params in scenario.parameters.items():
        lines += ["", f"[parameters.{component}]"] + [f'"{k}" = {value(v)}' for k, v in params.items()]
    for change in scenario.changes:
        lines += ["", "[[changes]]", f"at = {value(change['at'])}"]
        for component in set(change) - {"at"}:
            lines += [f"[changes.{component}]"] + [f'"{k}" = {value(v)}' for k, v in change[component].items()]
    return "\n".join(lines) + "\n"


def connections() -> list[Connection]:
    """The interface's wiring: measured plant outputs into the controller, references into the
    controller, commands and disturbances into the plant."""
    cons = [Connection("plant", f"y.{d}", "controller", f"eta.{d}") for d in DOFS]
    cons += [Connection("plant", f"y.{n}", "controller", f"nu.{n}") for n in NU]
    for key in ("eta_d", "eta_d_dot", "eta_d_ddot"):
        cons += [Connection("trajectory", f"{key}.{d}", "controller", f"{key}.{d}") for d in DOFS]
    cons += [Connection("controller", f"tau.{f}", "plant", f"tau.{f}") for f in FORCES]
    cons += [Connection("disturbance", f"w.{f}", "plant", f"w.{f}") for f in FORCES]
    return cons


def _dof(con: Connection) -> str | None:
    """The degree of freedom a connection to or from the controller carries (eta.z, nu.w, tau.Z: z)."""
    if "controller" not in (con.start_element, con.end_element):
        return None
    key = (con.end_connector if con.end_element == "controller" else con.start_connector).rpartition(".")[2]
    return next(DOFS[names.index(key)] for names in (DOFS, NU, FORCES) if key in names)


def wire(fmus: dict[str, Path], foreign, where: str, controlled=DOFS) -> list[Connection]:
    """The interface's connections these FMUs can make. A plant without the measured ``y.<v>`` feeds
    the controller its true ``eta.<v>``/``nu.<v>``. A ScenarioError names every connection of a
    ``controlled`` DOF that cannot be made (a controller input without a source, a command the plant does
    not take); those of the other DOF are left out, the controller's inputs held at their start, 0, with
    one CosimWarning naming them. CosimWarnings also say which plant inputs the disturbance cannot reach,
    which true state the controller reads, and which outputs of the ``foreign`` components are unused."""
    variables = {c: _variables(str(p)) for c, p in fmus.items()}

    def has(comp, name, causality):
        return variables[comp].get(name, (None,))[0] == causality

    made, missing, held, unreached, true_state = [], [], [], [], []
    for con in connections():
        if con.start_connector.startswith("y.") and not has("plant", con.start_connector, "output") \
                and has("plant", con.end_connector, "output"):
            true_state.append(con.end_connector)  # y.z -> eta.z is the plant's eta.z -> eta.z
            con = replace(con, start_connector=con.end_connector)
        if has(con.start_element, con.start_connector, "output") and has(con.end_element, con.end_connector, "input"):
            made.append(con)
        elif _dof(con) is None:
            unreached.append(con.end_connector)
        else:
            (missing if _dof(con) in controlled else held).append(con)
    name = {c: f"{c} ({p.name})" for c, p in fmus.items()}
    if missing:
        raise ScenarioError(f"{where}: " + "; ".join(
            f"{name['plant']} has no output {con.start_connector}"
            + (f" or {con.end_connector}" if con.start_connector.startswith("y.") else "")
            + f" for the controller's input {con.end_connector}" if con.end_element == "controller" else
            f"{name[con.end_element]} has no input {con.end_connector} for the controller's output "
            f"{con.start_connector}" for con in missing)
            + f" (controlled DOF: {', '.join(d for d in DOFS if d in controlled)}; docs/vehicle.md)")
    notes = []
    if true_state:
        notes.append(f"{name['plant']} has no measured y.*: the controller reads its true {', '.join(true_state)}")
    if held:
        inputs = [con.end_connector for con in held if con.end_element == "controller"]
        outputs = [con.start_connector for con in held if con.start_element == "controller"]
        free = ", ".join(d for d in DOFS if d not in controlled)
        notes.append(f"{name['plant']} is left unconnected in the DOF the controller does not control ({free}): "
                     + "; ".join(part for part in (
                         inputs and f"the controller's inputs {', '.join(inputs)} are held at 0",
                         outputs and f"its commands {', '.join(outputs)} are not taken") if part))
    if unreached:
        notes.append(f"{name['plant']} has no input {', '.join(unreached)}: the disturbance does not reach it")
    for comp in foreign:
        used = {con.start_connector for con in made if con.start_element == comp}
        unused = [n for n, (causality, _, _) in variables[comp].items() if causality == "output" and n not in used]
        if unused:
            notes.append(f"{name[comp]}: outputs left unused: {', '.join(unused)}")
    for note in notes:
        warnings.warn(note, CosimWarning, stacklevel=3)
    return made


def check_nominal(scenario: Scenario, fmus: dict[str, Path]) -> None:
    """Warn when the scenario sets a plant whose mass or net buoyancy differs from the controller's
    nominal model (by more than 1 % of nominal.m or of nominal.W) while it leaves every ``nominal.*`` at
    the controller FMU's start values (Leonard's). Only the scenario's own values are compared, not a
    campaign's draws, and only on a plant that names its mass and buoyancy ``m`` and ``B`` (``g``
    9.81 m/s2 unless it has one)."""
    if any(k.startswith("nominal.") for k in scenario.parameters.get("controller", {})):
        return
    plant = {**parameter_starts(fmus["plant"]), **scenario.plant_values()}
    nominal = parameter_starts(fmus["controller"])
    if not ({"m", "B"} <= set(plant) and {"nominal.m", "nominal.W", "nominal.B"} <= set(nominal)):
        return
    m, net = plant["m"], plant["B"] - plant["m"] * plant.get("g", 9.81)
    m_n, net_n, W_n = nominal["nominal.m"], nominal["nominal.B"] - nominal["nominal.W"], nominal["nominal.W"]
    if abs(m - m_n) > 0.01 * m_n or abs(net - net_n) > 0.01 * W_n:
        warnings.warn(f"{scenario.source}: the plant has m = {m:g} kg and net buoyancy B - m g = {net:.4g} N, but "
                      f"every nominal.* of the controller is left at its defaults, Leonard's (nominal.m = {m_n:g} kg, "
                      f"nominal.B - nominal.W = {net_n:.4g} N): set them in [parameters.controller] for this vehicle",
                      CosimWarning, stacklevel=3)


@lru_cache(maxsize=32)
def _model_description(fmu: str):
    if not zipfile.is_zipfile(fmu):
        raise ScenarioError(f"{fmu} is not an FMU (not a zip archive)")
    try:
        return read_model_description(fmu)
    except Exception as err:  # fmpy raises what its XML and zip readers raise
        raise ScenarioError(f"{fmu} has no readable modelDescription.xml: {err}") from None


@lru_cache(maxsize=32)
def _variables(fmu: str) -> dict:
    """name -> (causality, type, unit) of an FMU's variables."""
    return {v.name: (v.causality, kind(v), v.unit if hasattr(v, "unit") else None)
            for v in _model_description(fmu).modelVariables}


def parameter_starts(fmu: str | Path) -> dict:
    """The start values of an FMU's parameters, as Python floats, ints and booleans."""
    cast = {"Real": float, "Integer": int, "Boolean": lambda x: x == "true"}  # fmpy gives starts as text
    return {v.name: cast.get(kind(v), str)(v.start) for v in _model_description(str(fmu)).modelVariables
            if v.causality == "parameter"}


def variable_types(fmus: dict[str, Path]) -> dict:
    return {(comp, name): info for comp, path in fmus.items() for name, info in _variables(str(path)).items()}


def build_system(scenario: Scenario, law: str, fmu_dir: str | Path, base: Path | None = None,
                 overrides: dict | None = None, algorithm: str = "jacobi") -> System:
    """The system for one scenario and law, written for the coupling ``algorithm``: it records it, and
    tells the controller the command delay it imposes unless the scenario or ``overrides`` set
    ``delay``; ``overrides`` adds parameter values per component."""
    scenario.validate()
    if law not in LAWS:
        raise ScenarioError(f"unknown law {law!r}; known laws: {', '.join(LAWS)}")
    if algorithm not in COMMAND_DELAY:
        raise ScenarioError(f"unknown algorithm {algorithm!r}; choose one of {', '.join(COMMAND_DELAY)}")
    fmu_dir = Path(fmu_dir).resolve()
    base = (base or fmu_dir).resolve()
    fmus = scenario.fmu_files(fmu_dir)
    for comp, path in fmus.items():
        try:
            _variables(str(path))
        except ScenarioError as err:
            raise ScenarioError(f"{scenario.source}: fmus.{comp}: {err}") from None
    check_nominal(scenario, fmus)
    components = []
    for comp, path in fmus.items():
        params = scenario.plant_values() if comp == "plant" else dict(scenario.parameters.get(comp, {}))
        params.update((overrides or {}).get(comp, {}))
        known = _variables(str(path))
        if comp == "controller":
            params["law"] = LAWS.index(law)
            params.setdefault("Ts", float(scenario.step_size))
            if "delay" in known:
                params.setdefault("delay", COMMAND_DELAY[algorithm])
        components.append(Component(comp, relative_source(path, base),
                                    _typed(params, known, f"{scenario.source}: parameters.{comp}", path)))
    changes = [Change(float(change["at"]), comp, _typed(values, _variables(str(fmus[comp])),
                                                        f"{scenario.source}: changes[{i}].{comp}", fmus[comp]))
               for i, change in enumerate(scenario.changes, start=1) for comp, values in change.items() if comp != "at"]
    ctrl = {**parameter_starts(fmus["controller"]), **next(c for c in components if c.name == "controller").parameters}
    controlled = [d for d in DOFS if ctrl.get(f"controlled.{d}", True)]
    return System(f"{scenario.name}_{law}", components, wire(fmus, scenario.fmus, scenario.source, controlled), 0.0,
                  float(scenario.stop_time), float(scenario.step_size), base=base, algorithm=algorithm,
                  changes=changes)


def _typed(values: dict, known: dict, where: str, fmu: Path) -> dict:
    """``values`` checked against the parameters ``known`` of the FMU ``fmu``, Reals as floats; a
    ScenarioError names ``where`` and the value at fault."""
    typed = {}
    for name, v in values.items():
        if name not in known or known[name][0] != "parameter":
            raise ScenarioError(f"{where}: {name!r} is not a parameter of {fmu.name}")
        kind = known[name][1]
        ok = {"Real": isinstance(v, (int, float)) and not isinstance(v, bool),
              "Integer": isinstance(v, int) and not isinstance(v, bool),
              "Boolean": isinstance(v, bool), "String": isinstance(v, str)}[kind]
        if not ok:
            raise ScenarioError(f"{where}.{name} = {v!r} must be {kind}")
        typed[name] = float(v) if kind == "Real" else v
    return typed


def write_system(system: System, path: str | Path) -> Path:
    """Write ``system`` as an SSD next to which its relative FMU sources resolve."""
    path = Path(path).resolve()
    fmus = {c.name: system.fmu_path(c) for c in system.components}
    rebased = replace(system, components=[Component(c.name, relative_source(fmus[c.name], path.parent), c.parameters)
                                          for c in system.components], base=path.parent)
    try:
        return write_ssd(rebased, path, variable_types(fmus))
    except SspError as err:
        raise ScenarioError(str(err)) from None
