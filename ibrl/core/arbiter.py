"""Subsumption arbitration (Brooks 1986): the highest layer that fires wins.

Layers are :class:`~ibrl.core.protocols.Behaviour` objects listed from the
highest priority down; the learner's proposal is the bottom layer and acts
when no layer fires.  The arbiter reports which layer acted, so a run can
count reflex activations and the learner can record the action actually
executed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

from ibrl.core.errors import ConfigError

LEARNER = "learner"
"""The name under which the learner, the bottom layer, is counted and reported (reserved)."""


@dataclass(frozen=True)
class Decision:
    """The outcome of one arbitration: the action to execute and the layer that chose it."""

    action: int
    layer: str
    overridden: bool  # True when a layer above the learner acted (even if it chose the same action)


class Arbiter:
    """Layers behaviours above a learner; ``decide`` returns a :class:`Decision`.

    Parameters
    ----------
    layers:
        :class:`~ibrl.core.Behaviour` objects, from the highest priority
        down (empty: the learner always acts).  Each needs a ``name``.
    reflex_penalty:
        The learner's reward on a step a layer took over, instead of the
        env's (the paper's strong negative reinforcement); ``None`` keeps
        the env's reward.
    penalise_proposal:
        Also move the learner's vetoed proposal towards ``reflex_penalty``
        (``agent.learn_from_suppressed``) when the layer executed a
        different action; needs a ``reflex_penalty``.  Off in the paper.

    Attributes
    ----------
    activations : dict[str, int]
        Per layer name, and :data:`LEARNER`, how many decisions that layer
        made since construction or :meth:`reset_counts`.

    Raises
    ------
    ConfigError
        If a layer's ``name`` is missing, not a string or empty; if two
        layers share a name; or if a layer is named ``"learner"``
        (:data:`LEARNER`, reserved for the bottom layer); if
        ``reflex_penalty`` is not a finite number or ``None``.
    """

    def __init__(self, layers: Sequence[Any] = (), reflex_penalty: float | None = None,
                 penalise_proposal: bool = False):
        self.layers = list(layers)
        self.reflex_penalty = reflex_penalty
        self.penalise_proposal = penalise_proposal
        if reflex_penalty is not None and (isinstance(reflex_penalty, bool) or not isinstance(
                reflex_penalty, (int, float)) or not math.isfinite(reflex_penalty)):
            raise ConfigError(f"reflex_penalty must be a finite number or None, got {reflex_penalty!r}")
        names = [getattr(b, "name", None) for b in self.layers]
        if any(not isinstance(n, str) or not n for n in names):
            raise ConfigError(f"every arbiter layer needs a non-empty string name, got {names}")
        if len(set(names)) != len(names) or LEARNER in names:
            raise ConfigError(f"arbiter layer names must be unique and not {LEARNER!r}, got {names}")
        self.activations: dict[str, int] = {n: 0 for n in names}
        self.activations[LEARNER] = 0

    def decide(self, obs: Any, info: dict, proposal: int) -> Decision:
        """Ask each layer from the top; the first non-None proposal wins, else the learner's ``proposal``.

        Parameters
        ----------
        obs, info:
            The raw observation and ``info`` dict of the last env step,
            passed to each layer's ``propose``.
        proposal:
            The learner's action.

        Returns
        -------
        Decision
            ``action`` (an int), ``layer`` (the name of the layer that
            acted, or :data:`LEARNER`) and ``overridden`` (a layer above the
            learner acted).  The acting layer's count in ``activations`` is
            incremented.  Layers below the one that fired are not asked.
        """
        for layer in self.layers:
            action = layer.propose(obs, info)
            if action is not None:
                self.activations[layer.name] += 1
                return Decision(int(action), layer.name, True)
        self.activations[LEARNER] += 1
        return Decision(int(proposal), LEARNER, False)

    def learner_reward(self, decision: Decision, reward: float) -> float:
        """The reward the learner records for ``decision``: ``reflex_penalty`` if a layer acted (and one is set)."""
        if decision.overridden and self.reflex_penalty is not None:
            return float(self.reflex_penalty)
        return reward

    def reset_counts(self) -> None:
        """Set every activation count back to 0."""
        for name in self.activations:
            self.activations[name] = 0
