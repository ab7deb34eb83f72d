"""det B and adj B of a small square matrix by cofactors, in any algebra (CasADi SX for the
emitted law, floats for the numpy reference): the allocation u = adj(B) a / det B of an m-output
loop is one formula on both sides, with no library between them."""

from __future__ import annotations

from typing import Any


def minor(B: list[list[Any]], i: int, j: int) -> list[list[Any]]:
    """B without row i and column j."""
    return [row[:j] + row[j + 1:] for k, row in enumerate(B) if k != i]


def determinant(B: list[list[Any]]) -> Any:
    """det B by cofactors along the first row (B a list of rows; m <= 3 stays short)."""
    if len(B) == 1:
        return B[0][0]
    return sum((-1) ** j * B[0][j] * determinant(minor(B, 0, j)) for j in range(len(B)))


def adjugate(B: list[list[Any]]) -> list[list[Any]]:
    """adj B, adj[j][i] = (-1)^(i+j) det minor(B, i, j), so that B^-1 = adj B / det B."""
    m = len(B)
    if m == 1:
        return [[1.0]]
    return [[(-1) ** (i + j) * determinant(minor(B, i, j)) for i in range(m)] for j in range(m)]


def rows_of(column_major: list[Any], m: int) -> list[list[Any]]:
    """B as rows from its column-major entries (how the emitted lie returns it)."""
    return [[column_major[j * m + i] for j in range(m)] for i in range(m)]


def row_norms(B: list[list[Any]], sqrt: Any) -> Any:
    """The product of B's row norms, Hadamard's bound on |det B| (sqrt of the algebra)."""
    out = 1.0
    for row in B:
        out = out * sqrt(sum(b * b for b in row))
    return out
