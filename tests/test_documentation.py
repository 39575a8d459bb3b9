"""Each FMU's documentation/index.html, rendered in a real browser (headless Chromium) and read back from its
DOM: every variable of the model description with its unit, the paper, the equations, nothing of our tree."""

from __future__ import annotations

import shutil
import subprocess
import zipfile
from html.parser import HTMLParser
from pathlib import Path

import pytest
from fmpy import read_model_description

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
         "--disable-sync", "--no-first-run"]
TITLE = ("Robust super-twisting-based disturbance observer for autonomous underwater vehicles: design, stability "
         "analysis, and real-time experiments")
# what only a page written from our source tree would say
FOREIGN = ("`", "SPEC.md", "controller/", "plant/", "cosim/", "fmus/", "README")
# what the controller's page must state, as its text reads in the browser
CONTROLLER = ("sigma = z2 + Gamma z1", "d_hat_dot = -K2 phi2(sigma_tilde)", "(13)", "(10)", "(50)", "(53)",
              "0  PD   (28)  tau_eta = Mn eta_d_ddot + (C_eta + D_eta) eta_d_dot + g_eta - Kp e - Kd e_dot",
              "1  PID", "2  RPD  (29)  PD - Mn d_hat - K_hat SGN(e_dot)", "K_hat_dot = beta ||e_dot||",
              "3  BS   (38)", "backstepping", "4  RBS  (39)", "(40)", "K2/2 > L", "K1 = sqrt(12 L)",
              "negative when the centre of buoyancy is above the CG", "rigid-body mass", "N m s/rad",
              "tunable", "delay = 1", "Ts must equal the communication step")


class _Page(HTMLParser):
    """The text of a rendered page and the rows of its tables."""

    def __init__(self):
        super().__init__()
        self.text, self.rows, self._row, self._cell = [], [], None, None

    def handle_starttag(self, tag, attrs):
        if tag == "tr":
            self._row = []
        elif tag in ("td", "th") and self._row is not None:
            self._cell = []

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self._row.append("".join(self._cell).strip())
            self._cell = None
        elif tag == "tr" and self._row is not None:
            self.rows.append(self._row)
            self._row = None

    def handle_data(self, data):
        self.text.append(data)
        if self._cell is not None:
            self._cell.append(data)


def dom(page: Path, profile: Path) -> _Page:
    """``page`` (a local HTML file) as Chromium's DOM after loading it, with a fresh ``profile`` folder."""
    res = subprocess.run([CHROMIUM, *FLAGS, f"--user-data-dir={profile}", "--dump-dom", page.as_uri()],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and "<html" in res.stdout, res.stderr[-2000:]
    parsed = _Page()
    parsed.feed(res.stdout)
    return parsed


def rendered(fmu, tmp_path) -> _Page:
    """The FMU's documentation page as Chromium's DOM after loading it from the extracted FMU."""
    with zipfile.ZipFile(fmu) as z:
        z.extract("documentation/index.html", tmp_path)
    return dom(tmp_path / "documentation" / "index.html", tmp_path / "profile")


@pytest.mark.skipif(CHROMIUM is None, reason="no chromium here (Debian: apt-get install chromium)")
@pytest.mark.parametrize("build", ["fmus", "fmus3"])
@pytest.mark.parametrize("name", ["StaController", "AuvPlant", "Trajectory", "Disturbance"])
def test_each_fmus_page_renders_with_every_variable_and_unit_the_paper_and_nothing_of_our_tree(
        request, tmp_path, build, name):
    fmu = request.getfixturevalue(build)[name]
    page = rendered(fmu, tmp_path)
    text = " ".join("".join(page.text).split())
    table = {row[0]: row for row in page.rows if len(row) == 7 and row[0] != "name"}  # the variables table
    md = read_model_description(str(fmu))
    for v in md.modelVariables:
        assert v.name in table, f"{name}: {v.name} is not on the page"
        assert table[v.name][5] == (v.unit or ""), f"{name}: {v.name} shows unit {table[v.name][5]!r}, not {v.unit}"
        assert table[v.name][2] == (v.variability or "continuous")
    assert f"Guerrero, Chemori, Creuze and Torres, {TITLE}" in text
    for foreign in FOREIGN:
        assert foreign not in text, f"{name}: the page says {foreign!r}"
    if name == "StaController":
        for said in CONTROLLER:
            assert " ".join(said.split()) in text, f"the controller's page does not say {said!r}"
        assert table["Kp.z"][5] == "N/m" and table["Kd.psi"][5] == "N.m.s/rad" and table["K2.z"][5] == "m/s3"
        assert table["Kp.z"][2] == "tunable" and table["nominal.m"][2] == "fixed"
        assert "0=PD, 1=PID, 2=RPD, 3=BS, 4=RBS" in table["law"][6]
    if name in ("StaController", "AuvPlant"):
        assert "StaController eta.*, nu.*" in text  # the wiring table
