"""mutmut with a profile: ``python -m tests.mutmut_profile PROFILE <mutmut command> [args]``.

mutmut reads one configuration, ``[tool.mutmut]`` in pyproject.toml. A profile is a table
``[tool.mutmut.profiles.<name>]`` laid over it key by key (mutmut ignores the table itself), so the
default run and a profile's run keep their own code to mutate, their own test selection and, with a
``mutants_dir`` of their own, their own verdicts. docs/mutation-testing.md says which to run when.
"""

from __future__ import annotations

import sys
from pathlib import Path

import mutmut.configuration

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib


def main() -> None:
    if len(sys.argv) < 3:
        sys.exit(__doc__.splitlines()[0])
    name = sys.argv.pop(1)
    table = tomllib.loads(Path("pyproject.toml").read_text("utf-8"))["tool"]["mutmut"]
    profiles = table.pop("profiles", {})
    if name not in profiles:
        sys.exit(f"no mutmut profile {name!r} in pyproject.toml; profiles: {', '.join(profiles) or 'none'}")
    merged = {**table, **profiles[name]}
    mutmut.configuration._config_reader = lambda: merged.get  # what mutmut asks for: (key, default) -> value
    mutmut.configuration.reset_config()
    from mutmut.__main__ import cli  # after the profile is in place: importing it reads the configuration

    # `python -m tests.mutmut_profile` imported this folder as the package `tests`; left in place, pytest would
    # import every test module through it, from this checkout instead of the mutants folder's copy, so a test
    # edited during a run would change the run's verdicts (and mutmut's test listing fails on the mismatch)
    sys.modules.pop("tests", None)
    cli()


if __name__ == "__main__":
    main()
