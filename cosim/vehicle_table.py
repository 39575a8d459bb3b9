"""The table of the same controller FMU on both vehicles (docs/vehicle.md), regenerated from runs.

    python -m cosim.vehicle_table [--out DIR]

Runs Leonard's nominal scenario and the BlueROV2 Heavy's (with ideal actuators, and with its eight
T200 thrusters as the scenario has them), PD and RPD, and prints the Markdown table.
"""

from __future__ import annotations

import argparse

from .api import run

ROWS = (  # (label, scenario, plant overrides)
    ("Leonard (s1_nominal)", "s1_nominal", {}),
    ("BlueROV2 Heavy, ideal actuators", "bluerov2_nominal", {"thrusters": 0}),
    ("BlueROV2 Heavy, eight T200s (bluerov2_nominal)", "bluerov2_nominal", {}),
)


def table(out: str = "results/vehicles", fmu_dir=None) -> str:
    lines = ["| vehicle | law | RMSE z (m) | RMSE psi (deg) |", "|---|---|---|---|"]
    for i, (label, scenario, plant) in enumerate(ROWS):
        entries = run(scenario, ["PD", "RPD"], out=f"{out}/{i}", progress=False, overrides={"plant": plant},
                      fmu_dir=fmu_dir)
        for law, entry in entries.items():
            rmse = entry["rmse"]
            lines.append(f"| {label} | {law} | {rmse['z']:.4f} | {rmse['psi']:.4f} |")
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(prog="python -m cosim.vehicle_table", description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="results/vehicles", help="where the runs are written")
    print(table(parser.parse_args(argv).out))


if __name__ == "__main__":
    main()
