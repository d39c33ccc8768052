"""The errors a run raises on its own (the env and config errors live in :mod:`ibrl.core.errors`)."""

from __future__ import annotations

from ibrl.core.errors import IbrlError


class RunError(IbrlError, RuntimeError):
    """The run could not go on (a NaN reward, an env error); what was written stays valid."""


class Interrupted(KeyboardInterrupt):
    """Ctrl-C (SIGINT) or SIGTERM asked the run to stop at the next step boundary.

    A :class:`KeyboardInterrupt`, so code that does not handle it stops as
    it would on a plain Ctrl-C; the run's state at that boundary is
    consistent (the checkpoint written on the way out resumes it exactly).
    """
