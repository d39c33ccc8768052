"""Credit assignment along the chain: eq. 2 carried back over an episode's neighbourhoods.

The seed's eq. 2 (:class:`ibrl.agents.WNNMUpdate`) is a one-step backup: the
value of the lamp travels back one neighbourhood per visit.  Two rules carry
it further within an episode, both built on eq. 2:

* ``wnnm_replay`` (:class:`WNNMReplayUpdate`): eq. 2 online, then at the
  episode's end a backward replay of the finished episode through the
  neighbourhoods it stored, targets recomputed from current values;
* ``wnnm_lambda`` (:class:`WNNMLambdaUpdate`): eq. 2 with eligibility
  traces over instance-action pairs (naive Q(λ)).

Both remember the running episode (bounded by its length), and that memory
is not the rule's: a rule is its parameters (:class:`EpisodicUpdate`), and
``state = rule.bind(chain)`` is its memory on one chain (an
:class:`EpisodeState`), which the agent owns and saves.  The state is
cleared at ``end_episode`` or when a new episode begins.  A second
``update`` for the same newest instance (the agent's
``learn_from_suppressed``) is applied as plain eq. 2 and not remembered: it
is not a step of the episode.
"""

from __future__ import annotations

import math

import numpy as np

from ibrl.core.errors import ConfigError
from ibrl.core.params import pop_private
from ibrl.core.protocols import Neighbourhood
from ibrl.core.registry import UPDATES
from ibrl.agents.updates import UpdateRuleBase, WNNMUpdate
from ibrl.core.state_io import state_class


def _held(chain, ids: np.ndarray) -> np.ndarray:
    """``ids`` without the ones the chain already evicted (the same array when none was)."""
    if chain.start == 0 or ids.shape[0] == 0 or int(ids.min()) >= chain.start:
        return ids
    return ids[ids >= chain.start]


def _held_neighbourhood(chain, nb: Neighbourhood) -> Neighbourhood:
    if chain.start == 0:
        return nb
    ids, scores = [], []
    for a_ids, a_scores in zip(nb.ids, nb.scores):
        keep = a_ids >= chain.start
        ids.append(a_ids[keep])
        scores.append(a_scores[keep])
    return Neighbourhood(tuple(ids), tuple(scores), nb.pooled)


@state_class
class EpisodeState:
    """An :class:`EpisodicUpdate` rule bound to one chain: what it remembers of the running episode.

    Made by ``rule.bind(chain)``; the agent owns it (``agent.update_state``)
    and its checkpoints store it, while the rule stays its parameters.
    ``update(previous, action, reward, q_now, terminal)`` and
    ``end_episode()`` are the :class:`~ibrl.core.UpdateRule` calls for this
    chain.  Attributes: ``rule``, ``chain``, ``episode`` (the chain's
    ``n_episodes`` when the memory began: a new episode clears it), ``newest``
    (the time id of the last episode step: a second ``update`` for it is the
    agent's extra, suppressed-proposal call) and the rule's own memory, set
    by :meth:`clear` (subclasses).
    """

    def __init__(self, rule, chain):
        self.rule, self.chain = rule, chain
        self.episode = chain.n_episodes
        self.newest = None
        self.clear()

    def clear(self) -> None:
        """Forget the running episode (subclasses reset their memory here)."""

    def update(self, previous: Neighbourhood, action: int, reward: float, q_now: np.ndarray, terminal: bool) -> None:
        """The rule's update for the transition into the chain's newest instance, with this memory."""
        chain = self.chain
        if self.episode != chain.n_episodes:  # an episode began without end_episode (the loop stopped mid-episode)
            self.episode = chain.n_episodes
            self.clear()
        new_step = self.newest != chain.newest
        self.newest = chain.newest
        self.rule.learn(self, new_step, previous, action, reward, q_now, terminal)

    def end_episode(self) -> None:
        """The episode ended at the chain's newest instance: the rule finishes it, then the memory is cleared."""
        self.rule.finish(self)
        self.clear()


class EpisodicUpdate(UpdateRuleBase):
    """Base of the update rules that remember the running episode: the rule is its parameters, the memory a bound state.

    ``bind(chain)`` returns the rule's :attr:`state_type` (an
    :class:`EpisodeState`) on ``chain``: :class:`ibrl.agents.InstanceAgent`
    binds its rule once, when it is built, and calls the state's ``update``
    and ``end_episode``.  A subclass writes ``learn(state, new_step,
    previous, action, reward, q_now, terminal)`` (``new_step`` False for a
    second call at the same newest instance) and ``finish(state)`` (the
    episode ended; the state is cleared after it).  The rule itself has no
    memory, so its own ``update(chain, ...)`` and ``end_episode(chain)``
    raise ConfigError: bind it first.
    """

    #: the class of the bound state (an EpisodeState subclass with the rule's memory)
    state_type: type = EpisodeState

    def bind(self, chain) -> EpisodeState:
        """This rule's memory on ``chain``, empty (see :class:`EpisodeState`)."""
        return self.state_type(self, chain)

    def update(self, chain, previous, action, reward, q_now, terminal) -> None:
        raise ConfigError(f"{type(self).__name__} remembers the running episode: bind it to the chain, "
                          "state = rule.bind(chain), and call state.update(previous, action, reward, q_now, terminal)")

    def end_episode(self, chain) -> None:
        raise ConfigError(f"{type(self).__name__} remembers the running episode: call end_episode() on its bound "
                          "state, rule.bind(chain)")

    def learn(self, state, new_step: bool, previous: Neighbourhood, action: int, reward: float, q_now: np.ndarray,
              terminal: bool) -> None:
        """:meth:`ibrl.core.UpdateRule.update` on ``state.chain`` with the memory ``state``; ``new_step`` False for a repeat call."""
        raise NotImplementedError(f"{type(self).__name__} must implement learn")

    def finish(self, state) -> None:
        """The episode ended (the state is cleared next); default: nothing to do."""

    # ------------------------------------------------------------ files written before bound states
    #: private attributes an old rule kept its memory in -> the state's attribute
    _LEGACY_MEMORY: dict = {}

    def state_from_legacy(self, chain) -> EpisodeState:
        """The bound state of a rule saved when it kept its memory in its own attributes, which are removed from it.

        The memory is taken over where it belongs to ``chain``'s running
        episode; otherwise the state starts empty, as the old rule would
        have cleared it at its next update.
        """
        legacy = pop_private(self)
        state = self.bind(chain)
        if legacy.get("_episode_key") == (chain.uid, chain.n_episodes):
            for old, new in self._LEGACY_MEMORY.items():
                if old in legacy:
                    setattr(state, new, legacy[old])
        last = legacy.get("_last_newest")
        if last is not None and last[0] == chain.uid:
            state.newest = last[1]
        return state


@state_class
class ReplayState(EpisodeState):
    """:class:`WNNMReplayUpdate`'s memory on a chain: ``steps``, one ``(N_{t-1}, a_t, r_t, terminal, t)`` per transition."""

    def clear(self) -> None:
        self.steps: list[tuple[Neighbourhood, int, float, bool, int]] = []

    def episode_length(self) -> int:
        """Number of transitions remembered for the running episode."""
        return len(self.steps)


class WNNMReplayUpdate(EpisodicUpdate, WNNMUpdate):
    """Eq. 2 online, plus ``sweeps`` backward replays of each finished episode (``end_episode``).

    The rule remembers, for each step ``t`` of the running episode, the
    neighbourhood ``N_{t-1}`` it was given, the executed action ``a_t``, the
    reward and whether ``t`` terminated (memory: one neighbourhood per step,
    at most ``k`` ids and scores per action).  At the episode's end, for
    ``t`` from the last transition back to the first::

        Q̂(s_t, ·) = Σ_i d_i Q[i, ·] / Σ_i d_i  over N_t, with CURRENT values (eq. 1)
        Q[i, a_t] += α ŵ_i (r_t + γ max_a Q̂(s_t, a) − Q[i, a_t])   for i in N_{t-1}

    repeated ``sweeps`` times.  ``Q̂(s_t)`` is re-estimated from ``s_t``'s
    stored neighbourhood rather than read from ``s_t``'s stored ``Q`` row:
    the row is the estimate made at time ``t`` and nothing updates it later,
    while the neighbours' values are what the backward pass has just changed
    at ``t + 1`` -- re-estimating is what carries a late reward back along
    the episode in one sweep.  The last instance's neighbourhood is never
    given to an update rule, so the last transition bootstraps from its
    stored row (its estimate, unchanged since).  Per-action pools are
    re-estimated per action; an action without held neighbours keeps its
    stored value.  With a chain ``capacity``, neighbours already evicted are
    skipped, and a step whose instance was evicted is not replayed.

    ``sweeps`` is an int >= 1; ``alpha``, ``gamma``, ``weights`` as for
    :class:`ibrl.agents.WNNMUpdate` (ConfigError from ``validate()``).
    """

    state_type = ReplayState
    _LEGACY_MEMORY = {"_steps": "steps"}

    def __init__(self, alpha: float = 0.2, gamma: float = 0.9, weights: str = "max", sweeps: int = 1):
        self.alpha = alpha
        self.gamma = gamma
        self.weights = weights
        self.sweeps = sweeps

    def validate(self) -> None:
        super().validate()
        if isinstance(self.sweeps, bool) or not isinstance(self.sweeps, (int, np.integer)) or self.sweeps < 1:
            raise ConfigError(f"wnnm_replay update: sweeps must be an integer >= 1, got {self.sweeps!r}")

    def learn(self, state: ReplayState, new_step: bool, previous: Neighbourhood, action: int, reward: float,
              q_now: np.ndarray, terminal: bool) -> None:
        if new_step:
            state.steps.append((previous, int(action), float(reward), bool(terminal), state.chain.newest))
        WNNMUpdate.update(self, state.chain, previous, action, reward, q_now, terminal)

    def _estimate(self, chain, nb: Neighbourhood, t: int) -> np.ndarray:
        """``Q̂(s_t, ·)`` from ``s_t``'s neighbourhood ``nb`` with current values (eq. 1)."""
        q = chain.q_buf[chain.slot_of(t)].copy()  # the stored row: kept where an action has no neighbour
        if nb.pooled:
            ids = _held(chain, nb.ids[0])
            if ids.shape[0]:
                w = nb.scores[0] if ids is nb.ids[0] else nb.scores[0][nb.ids[0] >= chain.start]
                q = (w @ chain.q_buf[chain.slot_of(ids)]) / w.sum()
            return q
        for a in range(chain.n_actions):
            ids = nb.ids[a]
            keep = ids >= chain.start
            if keep.any():
                w = nb.scores[a][keep]
                q[a] = float(w @ chain.q_buf[chain.slot_of(ids[keep]), a]) / float(w.sum())
        return q

    def finish(self, state: ReplayState) -> None:
        """Replay the finished episode backwards ``sweeps`` times (the state then forgets it)."""
        chain, steps = state.chain, state.steps
        for _ in range(int(self.sweeps)):
            for k in range(len(steps) - 1, -1, -1):
                previous, action, reward, terminal, t = steps[k]
                if not chain.held(t):
                    continue
                if terminal:
                    q_t = np.zeros(chain.n_actions)  # unused: the target is r_t alone
                elif k == len(steps) - 1:
                    q_t = chain.q_buf[chain.slot_of(t)].copy()
                else:
                    q_t = self._estimate(chain, steps[k + 1][0], t)
                WNNMUpdate.update(self, chain, _held_neighbourhood(chain, previous), action, reward, q_t, terminal)


@state_class
class TraceState(EpisodeState):
    """:class:`WNNMLambdaUpdate`'s memory on a chain: ``segments``, one ``(time ids, action, α·trace per id)`` per traced step."""

    def clear(self) -> None:
        self.segments: list[tuple[np.ndarray, int, np.ndarray]] = []

    def n_traced_pairs(self) -> int:
        """Number of instance-action pairs currently holding a trace (repeats across steps counted)."""
        return sum(ids.shape[0] for ids, _, _ in self.segments)


class WNNMLambdaUpdate(EpisodicUpdate, WNNMUpdate):
    """Eq. 2 with eligibility traces over neighbourhoods: naive Q(λ), accumulating traces.

    At the transition ``t-1 -> t`` with action ``a = a_t``, neighbours
    ``N_{t-1}`` (scores ``d_i``, spreading weights ``ŵ_i`` as ``weights``
    says) and target ``y = r_t + γ max_a Q(s_t, a)``:

    1. every earlier pair ``(j, b)`` with a trace ``e_jb`` decays,
       ``e_jb ← γλ e_jb``, and is dropped once ``e_jb < trace_cutoff``;
    2. the TD error of the step is the eq.-1 estimate's error,
       ``δ_t = Σ_i d_i (y − Q[i, a]) / Σ_i d_i`` over ``N_{t-1}`` (with no
       neighbours: ``y − Q[t-1, a]``, the stored estimate of ``s_{t-1}``);
    3. the neighbours move by eq. 2 exactly, ``Q[i, a] += α ŵ_i (y − Q[i, a])``,
       and every traced earlier pair by ``Q[j, b] += α e_jb δ_t``;
    4. the pairs ``(i, a)`` of ``N_{t-1}`` gain the trace ``ŵ_i``.

    So with ``lam = 0`` every earlier trace is 0 and dropped and the rule is
    :class:`ibrl.agents.WNNMUpdate` bit for bit.  Traces are not cut after an
    exploratory action (naive Q(λ), closer to Peng's Q(λ) than to
    Watkins's); ``watkins=True`` cuts them when ``a_t`` was not a maximiser
    of ``s_{t-1}``'s stored ``Q`` row (the values the policy acted on).
    Traces are cleared when ``t`` terminates, in ``end_episode`` and when a
    new episode begins.  Memory: one ``(ids, action, traces)`` segment per
    step still traced, at most ``k`` pairs each, and a segment lives at most
    ``1 + log(trace_cutoff / max ŵ) / log(γλ)`` steps (≈ 22 steps of 8
    pairs at γλ = 0.81 and the default cutoff 0.01 with ``weights="max"``);
    with ``γλ = 1`` the bound is the episode length.  Neighbours already
    evicted from a chain with a ``capacity`` lose their traces.

    ``lam`` in [0, 1], ``trace_cutoff`` in (0, 1); ``alpha``, ``gamma``,
    ``weights`` as for :class:`ibrl.agents.WNNMUpdate` (ConfigError from
    ``validate()``).
    """

    state_type = TraceState
    _LEGACY_MEMORY = {"_segments": "segments"}

    def __init__(self, alpha: float = 0.2, gamma: float = 0.9, weights: str = "max", lam: float = 0.9,
                 trace_cutoff: float = 0.01, watkins: bool = False):
        self.alpha = alpha
        self.gamma = gamma
        self.weights = weights
        self.lam = lam
        self.trace_cutoff = trace_cutoff
        self.watkins = watkins

    def validate(self) -> None:
        super().validate()
        if not 0.0 <= float(self.lam) <= 1.0:
            raise ConfigError(f"wnnm_lambda update: lam must be in [0, 1], got {self.lam}")
        if not 0.0 < float(self.trace_cutoff) < 1.0:
            raise ConfigError(f"wnnm_lambda update: trace_cutoff must be in (0, 1), got {self.trace_cutoff}")
        if not isinstance(self.watkins, (bool, np.bool_)):
            raise ConfigError(f"wnnm_lambda update: watkins must be true or false, got {self.watkins!r}")

    def learn(self, state: TraceState, new_step: bool, previous: Neighbourhood, action: int, reward: float,
              q_now: np.ndarray, terminal: bool) -> None:
        chain = state.chain
        if not new_step:
            WNNMUpdate.update(self, chain, previous, action, reward, q_now, terminal)
            return
        decay = float(self.gamma) * float(self.lam)
        floor = float(self.alpha) * float(self.trace_cutoff)  # traces are stored scaled by α
        before = chain.newest - 1
        if self.watkins and chain.held(before):
            row = chain.q_buf[chain.slot_of(before)]
            if row[action] < row.max():
                state.segments = []
        kept = []
        for ids, b, e in state.segments:
            e = e * decay
            keep = (e >= floor) & (ids >= chain.start)
            if keep.all():
                kept.append((ids, b, e))
            elif keep.any():
                kept.append((ids[keep], b, e[keep]))
        state.segments = kept
        ids, d = previous.ids[action], previous.scores[action]
        delta = 0.0
        if kept:
            target = reward if terminal else reward + self.gamma * max(q_now.tolist())
            held = _held(chain, ids)
            if held.shape[0]:
                w = d if held is ids else d[ids >= chain.start]
                current = chain.q_buf[chain.slot_of(held), action]
                delta = float(w @ (target - current)) / float(w.sum())
            elif chain.held(before):
                delta = target - float(chain.q_buf[chain.slot_of(before), action])
        WNNMUpdate.update(self, chain, previous, action, reward, q_now, terminal)  # eq. 2 on N_{t-1}, exactly
        for seg_ids, b, e in kept:
            column = chain.q_buf[:, b]
            slots = chain.slot_of(seg_ids)
            column[slots] = column[slots] + e * delta
        if terminal:
            state.segments = []
        elif ids.shape[0]:
            state.segments.append((ids, int(action), d * self.spreading_coefficient(d)))


UPDATES.register("wnnm_replay", WNNMReplayUpdate)
UPDATES.register("wnnm_lambda", WNNMLambdaUpdate)

__all__ = ["EpisodeState", "EpisodicUpdate", "ReplayState", "TraceState", "WNNMReplayUpdate", "WNNMLambdaUpdate"]
