"""The underwater vehicle: Fossen 6-DOF rigid body and hydrodynamics (Appendix A).

What the plant FMU runs uses the standard library only; ``plant/dynamics.py`` is the numpy matrix
form it is tested against.
"""
