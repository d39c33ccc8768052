"""Exceptions raised by ibrl.

Every error names what is wrong and where.  Errors about bad values subclass
:class:`ValueError` so generic ``except ValueError`` handlers still work.
"""

from __future__ import annotations


class IbrlError(Exception):
    """Base class of every exception ibrl raises on purpose."""


class InvalidInstanceError(IbrlError, ValueError):
    """An instance (action, observation, reward) cannot enter the chain.

    Raised by :meth:`InstanceChain.append` / ``begin_episode`` (no open
    episode, action out of range, features of the wrong shape, dtype or
    levels, a reward that is NaN or infinite) and by an agent's ``step``
    (no episode running, bad ``executed_action`` or reward), before
    anything is written: the chain is left unchanged.
    """


class ObservationError(IbrlError, ValueError):
    """An observation does not belong to the space its encoder was built for.

    Raised by :meth:`Encoder.encode` (the message names the part of the
    observation at fault), and by :class:`Encoder` itself for a space it
    cannot encode or global feature indices outside the features.
    """


class ChainFormatError(IbrlError, ValueError):
    """A saved chain or checkpoint is missing, truncated, corrupted or of another kind or format version.

    Raised when reading one (``InstanceChain.load``, checkpoint loading); the
    message names the file and what is wrong with it.
    """


class UnknownNameError(IbrlError, KeyError):
    """A registry lookup failed; the message lists the names available.

    Raised by :meth:`Registry.get` (and the ``make_*`` factories that use
    it).  A :class:`KeyError` whose ``str()`` is the plain message.
    """

    def __str__(self) -> str:  # KeyError quotes its argument; keep the message readable
        return str(self.args[0]) if self.args else ""


class PluginLoadError(IbrlError, ImportError):
    """A third-party plugin registered through an entry point failed to import.

    Raised by :meth:`Registry.get` when the plugin is selected (listing the
    names only warns); the message names the entry point and its group, and
    the import error is chained as ``__cause__``.
    """


class MetricStateError(IbrlError, RuntimeError):
    """A metric's state is used out of turn: a rollout's query on a chain that changed since it began.

    (A state bound to a chain cannot fall behind it: the chain pushes every
    append into it.)  A metric written to the bare ``Metric`` protocol may
    raise it too, when it cannot catch up with an evicting chain.
    """


class StaleRolloutError(IbrlError, RuntimeError):
    """A rollout state is used after its agent changed, or with another agent.

    Raised by ``agent.predict(obs, state)``: a :class:`~ibrl.agents.base.RolloutState`
    acts against the memory its agent had when the state was made; once the
    agent learned or stored an instance, start a new one (``state=None``).
    """


class ConfigError(IbrlError, ValueError):
    """A parameter is out of range or inconsistent with the others.

    Raised when a component is built or validated (``InstanceChain``,
    ``Arbiter``, a metric's, selector's or update rule's ``validate()``,
    which agents call at construction), and by the ``ibrl`` command (e.g.
    an override other than ``train.*``/``output.*`` on ``resume=``).
    """


class InvalidActionError(IbrlError, ValueError):
    """An env's ``step`` was given something that is not one of its actions.

    Raised by every ibrl env (Khepera, ``.POMDP``, highway); the message
    names the value and the actions the env has.
    """


class ResetNeeded(IbrlError, RuntimeError):
    """An env's ``step`` was called before ``reset`` (or after the episode ended, where the env says so)."""
