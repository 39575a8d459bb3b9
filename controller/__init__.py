"""Observer and control laws, nominal model, references and disturbances.

What the FMUs run uses the standard library only; ``controller/nominal_matrices.py`` is the numpy
matrix form of the nominal model that the scalar code is tested against.
"""
