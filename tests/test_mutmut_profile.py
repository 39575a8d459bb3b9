"""``python -m tests.mutmut_profile``: mutmut runs with the profile's table and imports the tests it copied."""

from __future__ import annotations

import sys

import pytest


def test_a_profile_is_laid_over_the_table_and_pytest_imports_the_tests_from_the_mutants_folder(monkeypatch):
    """mutmut copies the tests into the profile's mutants folder and runs them there. Left in sys.modules, the
    package ``tests`` that ``python -m tests.mutmut_profile`` imported made pytest load every test module from
    this checkout instead: a test edited during a run changed that run's verdicts."""
    configuration = pytest.importorskip("mutmut.configuration")
    mutmut_main = pytest.importorskip("mutmut.__main__")
    from tests import mutmut_profile  # imports mutmut, so only where it is installed
    seen = {}

    def cli():
        cfg = configuration.config()
        seen.update(tests="tests" in sys.modules, mutants_dir=str(cfg.mutants_dir), only_mutate=cfg.only_mutate)

    monkeypatch.setattr(mutmut_main, "cli", cli)
    monkeypatch.setattr(configuration, "_config_reader", configuration._config_reader)  # undone after the test
    monkeypatch.setitem(sys.modules, "tests", sys.modules["tests"])
    monkeypatch.setattr(sys, "argv", ["mutmut_profile", "studies", "run"])
    try:
        mutmut_profile.main()
    finally:
        monkeypatch.undo()
        configuration.reset_config()
    assert seen == {"tests": False, "mutants_dir": "mutants-studies",
                    "only_mutate": ["cosim/studies/*", "cosim/clock.py", "cosim/paper.py"]}
