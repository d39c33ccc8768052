"""The errors a run raises on its own, and how the console scripts report the user's errors.

The env and config errors live in :mod:`ibrl.core.errors`.  Every
:class:`~ibrl.core.errors.IbrlError` stems from the user's input (a value,
a path, a file); the console scripts (``ibrl``, ``ibrl-report``,
``ibrl-plan``) print it as one line on stderr and exit with status 1
(:func:`report_user_error`), with no traceback unless the environment sets
``HYDRA_FULL_ERROR=1``.  Any other exception is a bug and keeps its
traceback.
"""

from __future__ import annotations

import os
import sys
from typing import Callable, TypeVar

from ibrl.core.errors import IbrlError

T = TypeVar("T")

#: Set to ``1`` to see the traceback of a user error too (Hydra's own switch for its errors).
FULL_ERROR_VAR = "HYDRA_FULL_ERROR"


class RunError(IbrlError, RuntimeError):
    """The run could not go on (a NaN reward, an env error); what was written stays valid."""


class Interrupted(KeyboardInterrupt):
    """Ctrl-C (SIGINT) or SIGTERM asked the run to stop at the next step boundary.

    A :class:`KeyboardInterrupt`, so code that does not handle it stops as
    it would on a plain Ctrl-C; the run's state at that boundary is
    consistent (the checkpoint written on the way out resumes it exactly).
    """


def full_error_wanted() -> bool:
    """Whether ``HYDRA_FULL_ERROR=1`` asks for tracebacks (the value Hydra itself tests for)."""
    return os.environ.get(FULL_ERROR_VAR) == "1"


def one_line(exc: BaseException) -> str:
    """``"<ErrorClass>: <message>"`` on a single line (a multi-line message is joined with ``" | "``)."""
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    return f"{type(exc).__name__}: {' | '.join(lines)}" if lines else type(exc).__name__


def report_user_error(prog: str, exc: BaseException) -> int:
    """Print ``"<prog>: error: <ErrorClass>: <message>"`` on stderr as one line; returns the exit status 1."""
    sys.stderr.write(f"{prog}: error: {one_line(exc)}\n")
    sys.stderr.flush()
    return 1


def run_reporting_user_errors(prog: str, func: Callable[[], T]) -> T | int:
    """``func()``; an :class:`IbrlError` becomes one line on stderr and the return value 1.

    With ``HYDRA_FULL_ERROR=1`` the error propagates (its traceback shows).
    Any other exception propagates unchanged.
    """
    try:
        return func()
    except IbrlError as exc:
        if full_error_wanted():
            raise
        return report_user_error(prog, exc)
