"""The front door and the manual: the README's length and links, the MkDocs site built strict (no broken link,
missing file or image), its pages rendered in a real browser, and the manual's generated tables equal to what
their commands give now."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from cosim.docs import DOCS, blocks, generators
from tests.test_documentation import CHROMIUM
from tests.test_documentation import dom as rendered

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def site(fmus, tmp_path_factory) -> Path:
    """The site as `mkdocs build --strict` writes it, the FMUs' own pages taken from the suite's build."""
    out = tmp_path_factory.mktemp("site")
    env = {**os.environ, "AUV_COSIM_FMUS": str(next(iter(fmus.values())).parent), "NO_MKDOCS_2_WARNING": "1"}
    res = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(out)], cwd=ROOT,
                         capture_output=True, text=True, env=env, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    return out


def test_the_readme_is_a_front_door_whose_links_all_resolve():
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 250
    targets = re.findall(r"\]\(([^)#]+)\)", text)
    assert targets and all((ROOT / t).exists() for t in targets), [t for t in targets if not (ROOT / t).exists()]
    assert "python3 -m venv .venv && .venv/bin/pip install -e \".[test]\" && .venv/bin/auv-cosim paper" in text
    ci = (ROOT / ".ci" / "run").read_text()
    assert ".venv/bin/python -m pytest" in text and ci.rstrip().endswith(".venv/bin/python -m pytest")


def test_the_site_builds_strict_with_every_page_and_each_fmus_own_page(site):
    for page in ("index.html", "paper/index.html", "vehicle/index.html", "other-tools/index.html",
                 "tank/index.html", "realtime/index.html", "performance/index.html", "development/index.html"):
        assert (site / page).is_file(), page
    for name in ("StaController", "AuvPlant", "Trajectory", "Disturbance"):
        assert "<h2>Variables</h2>" in (site / "fmus" / f"{name}.html").read_text()


@pytest.mark.skipif(CHROMIUM is None, reason="no chromium here (Debian: apt-get install chromium)")
def test_the_sites_index_and_a_job_page_render_in_a_browser(site, tmp_path):
    index = rendered(site / "index.html", tmp_path / "profile")
    text = " ".join("".join(index.text).split())
    assert "AUV STA co-simulation" in text and "One page per job" in text
    jobs = {row[0]: row for row in index.rows if len(row) == 3}
    assert jobs["put the controller on your vehicle"][1] == "Your vehicle"
    vehicle = rendered(site / "vehicle" / "index.html", tmp_path / "profile")
    text = " ".join("".join(vehicle.text).split())
    assert "Put the controller on your vehicle" in text and "held at 0" in text
    assert any(row[:2] == ["vehicle", "law"] for row in vehicle.rows)  # the generated table, as a table


@pytest.mark.parametrize("command", sorted(generators()))
def test_each_generated_table_in_the_manual_is_what_its_command_gives_now(command, fmus, tmp_path):
    """A stale table fails here; `python -m cosim.docs` rewrites them (the paper's tables are compared by
    tests/test_master.py::test_paper_reproduction_end_to_end)."""
    made = generators()[command](out=str(tmp_path), fmu_dir=next(iter(fmus.values())).parent)
    found = [blocks(page.read_text())[command] for page in DOCS.glob("*.md") if command in blocks(page.read_text())]
    assert found == [made.strip()], f"docs are stale: run python -m cosim.docs\n{made}"
