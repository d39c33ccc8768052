"""Float sums whose last bit does not depend on the Python version: :func:`sequential_sum`.

From Python 3.12 the built-in ``sum`` of floats is compensated (Neumaier's
algorithm), so ``sum([0.1] * 10)`` is ``1.0`` on 3.12 and
``0.9999999999999999`` on 3.11.  A figure, a weight or a value that ibrl
computes with ``sum`` would then differ in its last bits between the Python
versions ibrl supports, and a decision taken on a tie or a threshold can
flip with it: a run would not reproduce bit for bit across versions.
ibrl adds floats with :func:`sequential_sum` instead, the plain left-to-right
order that ``sum`` had up to 3.11 (and that a running ``total += x`` and the
compiled kernels use), on every version.
"""

from __future__ import annotations

from typing import Iterable

__all__ = ["sequential_sum"]


def sequential_sum(values: Iterable[float]) -> float:
    """``values`` added left to right from 0.0, one rounding per addition (``sum`` of Python <= 3.11)."""
    total = 0.0
    for v in values:
        total += v
    return total
