"""Thin pythonfmu shells that expose ``plant/`` and ``controller/`` as FMI 2.0 co-simulation FMUs.

``fmus/build.py`` bundles each shell with exactly the modules it imports, under a package name that
belongs to that FMU and its build alone, so the FMU runs its own code in any host.
"""
