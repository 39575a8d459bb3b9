"""The mass matrix M = M_RB + M_A (eq. 41-42) as rows of floats, its inverse and its definiteness.

Standard library only: the plant FMU builds its compiled model from these at initialisation. The
numpy form in ``plant/dynamics.py`` is the independent reference they are tested against.
"""

from __future__ import annotations

import math


def mass_matrix_rows(v) -> list[list[float]]:
    """M_RB with CG offset and products of inertia (41) plus M_A = -diag(X_udot ... N_rdot) (42)."""
    m, xG, yG, zG = v.m, v.xG, v.yG, v.zG
    return [
        [m - v.Xudot, 0.0, 0.0, 0.0, m * zG, -m * yG],
        [0.0, m - v.Yvdot, 0.0, -m * zG, 0.0, m * xG],
        [0.0, 0.0, m - v.Zwdot, m * yG, -m * xG, 0.0],
        [0.0, -m * zG, m * yG, v.Ix - v.Kpdot, -v.Ixy, -v.Ixz],
        [m * zG, 0.0, -m * xG, -v.Ixy, v.Iy - v.Mqdot, -v.Iyz],
        [-m * yG, m * xG, 0.0, -v.Ixz, -v.Iyz, v.Iz - v.Nrdot],
    ]


def cholesky_failure(A) -> tuple[int, float] | None:
    """None if the symmetric matrix A is positive definite, else (row, pivot) where Cholesky fails."""
    n = len(A)
    L = [[0.0] * n for _ in range(n)]
    for i in range(n):
        for j in range(i + 1):
            s = A[i][j] - sum(L[i][k] * L[j][k] for k in range(j))
            if i == j:
                if not s > 0.0:
                    return i, s
                L[i][i] = math.sqrt(s)
            else:
                L[i][j] = s / L[j][j]
    return None


def inverse(A) -> list[list[float]]:
    """A^-1 by Gauss-Jordan elimination with partial pivoting (A square and invertible)."""
    n = len(A)
    rows = [list(map(float, row)) + [1.0 if i == j else 0.0 for j in range(n)] for i, row in enumerate(A)]
    for col in range(n):
        pivot = max(range(col, n), key=lambda r: abs(rows[r][col]))
        if rows[pivot][col] == 0.0:
            raise ZeroDivisionError("the matrix is singular")
        rows[col], rows[pivot] = rows[pivot], rows[col]
        p = rows[col][col]
        rows[col] = [x / p for x in rows[col]]
        for r in range(n):
            if r != col and rows[r][col] != 0.0:
                f = rows[r][col]
                rows[r] = [a - f * b for a, b in zip(rows[r], rows[col])]
    return [row[n:] for row in rows]
