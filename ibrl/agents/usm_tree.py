"""The utile suffix tree of McCallum's USM: its leaves are the agent's states, grown where returns differ.

An instance's *history symbols* are read backwards from it: level ``2k``
is the observation of the instance ``k`` steps back, level ``2k + 1`` the
action that led into it (``-1`` for an episode's first instance); levels
past the episode's first instance read :data:`BEFORE` (a match never
crosses an episode boundary).  A node at level ``d`` splits on symbol
``d``: the root on the current observation, its children on the action
that led here, then the previous observation, and so on.  The observation
symbol is the whole encoded feature vector (with the reward, option
``match_reward``), interned as a small int.

Every node is *internal* (its split is a distinction the agent makes), a
*leaf* (a state) or *fringe*: the ``fringe_depth`` levels below each leaf,
the distinctions the agent could make next.  Each instance is deposited in
the leaf its history reaches and in the fringe nodes below it on its path.
A leaf holds the instances' transition statistics: for each action ``a``
the count ``n(L, a)`` of instances in ``L`` followed by ``a``, the sum of
the rewards that followed, and the counts of the leaves those transitions
reached (terminal transitions reach none).  The model's values::

    Q(L, a) = (Σ r + γ Σ_L' n(L, a, L') U(L')) / n(L, a)      (initial_q when n(L, a) = 0)
    U(L) = max_a Q(L, a)

are kept by prioritised sweeping (Moore & Atkeson 1993): each new
transition backs up its own pair, and a queue of predecessor pairs ordered
by how much their successor's value moved is worked through ``sweeps``
backups per step (a leaf's predecessors are queued once its value moved by
more than ``sweep_threshold`` since they were last queued).

:meth:`UtileSuffixTree.check` runs McCallum's utile distinction test on
the leaves that gained transitions since the last check: for each action
``a`` it compares, by a two-sample Kolmogorov-Smirnov test
(``scipy.stats.ks_2samp``), the future discounted returns
``r_{i+1} + γ U(L(i+1))`` of the instances followed by ``a`` in a fringe
node with those in its leaf; both sets must hold ``min_samples``
(:mod:`ibrl.agents.usm_ks`: one vectorised pass over all the round's pairs,
scipy only for those that may be significant).  The most
significant fringe node with a p-value below ``significance`` is promoted:
the nodes between the leaf and it become internal, their children leaves,
and the leaf's instances are deposited again (with new fringes below the
new leaves) and their transitions recounted.

The tree reads rewards and terminations from the agent's
:class:`~ibrl.core.chain.InstanceChain` (unbounded: time ids are slots) and
keeps what it derives: symbols, each instance's leaf and fringe path.
Instances added with ``learning=False`` are looked up, not deposited: they
take no part in the statistics.
"""

from __future__ import annotations

import heapq
import math

import numpy as np

from ibrl.agents.usm_ks import leaf_tests, screen
from ibrl.core.state_io import state_class
from ibrl.core.sums import sequential_sum

#: Node kinds.
INTERNAL, LEAF, FRINGE, DEAD = 0, 1, 2, 3
#: The symbol of every level past an episode's first instance.
BEFORE = -2


@state_class
class UtileSuffixTree:
    """The running state of a :class:`~ibrl.agents.usm.USMAgent`: tree, statistics, values (module docstring).

    Nodes are integer ids into parallel lists (the root is 0); instances are
    the chain's time ids.  The parameters are the agent's, copied here.
    """

    def __init__(self, n_actions: int, gamma: float, fringe_depth: int, significance: float, min_samples: int,
                 initial_depth: int, initial_q: float, sweeps: int, sweep_threshold: float, match_reward: bool,
                 max_depth: int | None = None):
        self.n_actions, self.gamma, self.fringe_depth = n_actions, float(gamma), fringe_depth
        self.significance, self.min_samples, self.initial_depth = float(significance), min_samples, initial_depth
        self.initial_q, self.sweeps, self.sweep_threshold = float(initial_q), sweeps, float(sweep_threshold)
        self.match_reward, self.max_depth = bool(match_reward), max_depth
        # nodes
        self.kind: list[int] = []
        self.level: list[int] = []
        self.parent: list[int] = []
        self.symbol: list[int] = []  # the symbol on the edge from the parent
        self.leaf_above: list[int] = []  # a fringe node's leaf (a leaf: itself; else -1)
        self.children: list[dict] = []
        self.members: list[list | None] = []  # a leaf's instances
        self.by_action: list[list | None] = []  # leaf or fringe: per action, its instances followed by that action
        self.fringe: list[list | None] = []  # a leaf's fringe nodes
        self.q: list[list | None] = []
        self.value: list[float] = []  # U of a leaf (0 elsewhere)
        self.propagated: list[float] = []  # U of a leaf when its predecessors were last queued
        self.count: list[list | None] = []
        self.reward_sum: list[list | None] = []
        self.successors: list[list | None] = []  # per action: {leaf: count}
        self.predecessors: list[dict | None] = []  # {leaf * n_actions + action: count}
        # instances
        self.obs_symbols: dict = {}
        self.obs_symbol: list[int] = []
        self.action: list[int] = []
        self.episode_start: list[int] = []
        self.leaf_of = np.full(64, -1, dtype=np.int32)
        self.fringe_of = np.full((64, max(fringe_depth, 1)), -1, dtype=np.int32)
        self.linked = np.zeros(64, dtype=bool)  # the transition i -> i + 1 is in the statistics
        # value queue and the leaves to test
        self.heap: list = []
        self.queued: dict = {}
        self.touched: dict = {}
        self.promotions = 0
        self._new_node(-1, BEFORE, LEAF if initial_depth == 0 else INTERNAL, 0)

    # ------------------------------------------------------------------ nodes
    def _new_node(self, parent: int, symbol, kind: int, level: int) -> int:
        node = len(self.kind)
        self.kind.append(kind)
        self.level.append(level)
        self.parent.append(parent)
        self.symbol.append(symbol)
        self.children.append({})
        self.value.append(self.initial_q if kind == LEAF else 0.0)
        self.propagated.append(self.value[-1])
        n = self.n_actions
        if kind == LEAF:
            self.leaf_above.append(node)
            self.members.append([])
            self.by_action.append([[] for _ in range(n)])
            self.fringe.append([])
            self.q.append([self.initial_q] * n)
            self.count.append([0] * n)
            self.reward_sum.append([0.0] * n)
            self.successors.append([{} for _ in range(n)])
            self.predecessors.append({})
        else:
            self.leaf_above.append(self.leaf_above[parent] if kind == FRINGE else -1)
            self.members.append(None)
            self.by_action.append([[] for _ in range(n)] if kind == FRINGE else None)
            for column in (self.fringe, self.q, self.count, self.reward_sum, self.successors, self.predecessors):
                column.append(None)
        if kind == FRINGE:
            self.fringe[self.leaf_above[node]].append(node)
        if parent >= 0:
            self.children[parent][symbol] = node
        return node

    def leaves(self) -> list[int]:
        """Ids of the leaves (the agent's states), in creation order."""
        return [node for node, kind in enumerate(self.kind) if kind == LEAF]

    def distinction_path(self, node: int) -> list[tuple[int, int]]:
        """``[(level, symbol), ...]`` from the root down to ``node``: the history suffix it stands for."""
        path = []
        while self.parent[node] >= 0:
            path.append((self.level[node] - 1, self.symbol[node]))
            node = self.parent[node]
        return path[::-1]

    # ---------------------------------------------------------- instances
    def history_symbol(self, t: int, level: int):
        """Symbol ``level`` of instance ``t``'s history (module docstring)."""
        i = t - (level >> 1)
        if i < self.episode_start[t]:
            return BEFORE
        return self.action[i] if level & 1 else self.obs_symbol[i]

    def _walk(self, t: int, node: int, create: bool) -> int:
        """The leaf instance ``t`` reaches from ``node``, creating nodes on the way (``create``), else -1."""
        return self.descend(self.obs_symbol, self.action, self.episode_start[t], t, node, create)

    def lookup(self, obs: list, act: list) -> int:
        """The leaf an episode's history reaches, read only: ``obs``/``act`` its symbols, oldest first; -1 off the tree.

        For a rollout against the tree (:meth:`~ibrl.agents.base.BaseAgent.predict`):
        an observation the tree never saw has the symbol None, in no branch.
        """
        return self.descend(obs, act, 0, len(obs) - 1, 0, False)

    def descend(self, obs, act, start: int, t: int, node: int, create: bool) -> int:
        """The leaf from ``node`` of the history whose symbols are ``obs[i]``, ``act[i]`` (episode from ``start``, newest ``t``)."""
        kind, children, level = self.kind, self.children, self.level
        while kind[node] == INTERNAL:
            d = level[node]
            i = t - (d >> 1)
            s = BEFORE if i < start else act[i] if d & 1 else obs[i]
            child = children[node].get(s)
            if child is None:
                if not create:
                    return -1
                child = self._new_node(node, s, INTERNAL if d + 1 < self.initial_depth else LEAF, d + 1)
            node = child
        return node

    def _deposit(self, t: int, node: int) -> int:
        """Deposit instance ``t`` from ``node`` down: its leaf, members and fringe path; returns the leaf."""
        leaf = self._walk(t, node, True)
        self.leaf_of[t] = leaf
        self.members[leaf].append(t)
        node, path = leaf, self.fringe_of[t]
        for j in range(self.fringe_depth):
            s = self.history_symbol(t, self.level[node])
            child = self.children[node].get(s)
            if child is None:
                child = self._new_node(node, s, FRINGE, self.level[node] + 1)
            path[j] = node = child
        return leaf

    def _grow(self, t: int) -> None:
        size = self.leaf_of.shape[0]
        if t < size:
            return
        new = max(2 * size, t + 1)
        leaf_of = np.full(new, -1, dtype=np.int32)
        leaf_of[:size] = self.leaf_of
        fringe_of = np.full((new, self.fringe_of.shape[1]), -1, dtype=np.int32)
        fringe_of[:size] = self.fringe_of
        linked = np.zeros(new, dtype=bool)
        linked[:size] = self.linked
        self.leaf_of, self.fringe_of, self.linked = leaf_of, fringe_of, linked

    def add(self, chain, learning: bool = True) -> int:
        """Take in the chain's newest instance; returns its leaf (-1: off the tree, only when not learning).

        With ``learning``, the instance is deposited and the transition into
        it (when it is not an episode's first) joins the statistics, followed
        by ``sweeps`` value backups.  The chain must be unbounded and every
        earlier instance added in order.
        """
        t = chain.newest
        if t != len(self.action):
            raise ValueError(f"UtileSuffixTree.add: instance {t} arrives after {len(self.action)} instances")
        s = chain.slot_of(t)
        action = int(chain.actions_buf[s])
        key = chain.features_buf[s].tobytes()
        if self.match_reward:
            key += np.float64(chain.rewards_buf[s]).tobytes()
        symbol = self.obs_symbols.get(key)
        if symbol is None:
            symbol = self.obs_symbols[key] = len(self.obs_symbols)
        self.obs_symbol.append(symbol)
        self.action.append(action)
        self.episode_start.append(t if action == -1 else self.episode_start[t - 1])
        self._grow(t)
        if not learning:
            return self._walk(t, 0, False)  # looked up, not deposited: leaf_of[t] stays -1
        leaf = self._deposit(t, 0)
        previous = int(self.leaf_of[t - 1]) if action != -1 else -1
        if previous >= 0:
            self._link(t - 1, action, float(chain.rewards_buf[s]), bool(chain.terminal_buf[s]))
            self._backup(previous, action)
            self._refresh(previous)
            self._sweep(self.sweeps)
        return leaf

    # ------------------------------------------------------------ statistics
    def _link(self, i: int, action: int, reward: float, terminal: bool) -> None:
        """Put the transition ``i -> i + 1`` (by ``action``, with ``reward``) into the statistics."""
        leaf = int(self.leaf_of[i])
        self.count[leaf][action] += 1
        self.reward_sum[leaf][action] += reward
        if not terminal:
            self._add_successor(leaf, action, int(self.leaf_of[i + 1]), 1)
        self.by_action[leaf][action].append(i)
        for node in self.fringe_of[i].tolist()[: self.fringe_depth]:
            self.by_action[node][action].append(i)
        self.linked[i] = True
        self.touched[leaf] = None

    def _add_successor(self, leaf: int, action: int, target: int, c: int) -> None:
        successors = self.successors[leaf][action]
        successors[target] = successors.get(target, 0) + c
        key = leaf * self.n_actions + action
        predecessors = self.predecessors[target]
        predecessors[key] = predecessors.get(key, 0) + c

    def _backup(self, leaf: int, action: int) -> None:
        n = self.count[leaf][action]
        if n == 0:
            self.q[leaf][action] = self.initial_q
            return
        value = self.value
        future = sequential_sum([c * value[s] for s, c in self.successors[leaf][action].items()])
        self.q[leaf][action] = (self.reward_sum[leaf][action] + self.gamma * future) / n

    def _refresh(self, leaf: int) -> None:
        """``U(leaf) = max Q(leaf, ·)``; queue the predecessor pairs once it moved past ``sweep_threshold``.

        The move is measured from the value last propagated, so that many
        small changes add up instead of each being dropped; every
        predecessor pair is queued then (its priority, the move times the
        share of its transitions that reach ``leaf``, only orders the queue).
        """
        new = max(self.q[leaf])
        self.value[leaf] = new
        delta = abs(new - self.propagated[leaf])
        if delta <= self.sweep_threshold:
            return
        self.propagated[leaf] = new
        n_actions, count, queued, heap = self.n_actions, self.count, self.queued, self.heap
        for key, c in self.predecessors[leaf].items():  # _push, inlined: the hot loop of a step
            priority = delta * c / count[key // n_actions][key % n_actions]
            if priority > queued.get(key, -1.0):
                queued[key] = priority
                heapq.heappush(heap, (-priority, key))

    def _push(self, key: int, priority: float) -> None:
        if priority > self.queued.get(key, -1.0):
            self.queued[key] = priority
            heapq.heappush(self.heap, (-priority, key))

    def _sweep(self, budget: int) -> int:
        """At most ``budget`` backups from the queue, highest priority first; returns how many were made.

        Each is :meth:`_backup` then :meth:`_refresh`, written out here: this
        loop is most of a step's cost.
        """
        heap, queued, done = self.heap, self.queued, 0
        n_actions, kind, q, count, reward_sum, successors = (self.n_actions, self.kind, self.q, self.count,
                                                             self.reward_sum, self.successors)
        value, propagated, predecessors = self.value, self.propagated, self.predecessors
        gamma, threshold, initial_q, heappop, heappush = (self.gamma, self.sweep_threshold, self.initial_q,
                                                          heapq.heappop, heapq.heappush)
        while heap and done < budget:
            priority, key = heappop(heap)
            if queued.get(key) != -priority:
                continue  # a stale entry: the pair was queued again higher, or already backed up
            del queued[key]
            leaf, action = divmod(key, n_actions)
            if kind[leaf] != LEAF:
                continue
            done += 1
            n = count[leaf][action]
            if n == 0:
                q[leaf][action] = initial_q
            else:
                future = sequential_sum([c * value[s] for s, c in successors[leaf][action].items()])
                q[leaf][action] = (reward_sum[leaf][action] + gamma * future) / n
            new = max(q[leaf])
            value[leaf] = new
            delta = abs(new - propagated[leaf])
            if delta <= threshold:
                continue
            propagated[leaf] = new
            for key, c in predecessors[leaf].items():
                priority = delta * c / count[key // n_actions][key % n_actions]
                if priority > queued.get(key, -1.0):
                    queued[key] = priority
                    heappush(heap, (-priority, key))
        return done

    def flush(self, max_backups: int = 10_000_000) -> int:
        """Work the queue until it is empty (or ``max_backups``); returns the backups made."""
        return self._sweep(max_backups)

    def q_of(self, leaf: int) -> list[float]:
        """``Q(leaf, ·)`` (a new list); ``initial_q`` for every action when ``leaf`` is -1."""
        return [self.initial_q] * self.n_actions if leaf < 0 else list(self.q[leaf])

    # ------------------------------------------------------------ utile distinctions
    def returns(self, chain, instances, value: np.ndarray | None = None) -> np.ndarray:
        """``r_{i+1} + γ U(L(i+1))`` for each instance ``i`` (no bootstrap past a terminal ``i + 1``).

        ``value``: ``np.asarray(self.value)``, when the caller has it already.
        """
        ids = np.asarray(instances, dtype=np.int64) + 1
        if value is None:
            value = np.asarray(self.value)
        future = value[self.leaf_of[ids]] * ~chain.terminal_buf[ids]
        return chain.rewards_buf[ids] + self.gamma * future

    def screen(self) -> float:
        """The scaled KS statistic below which no scipy test is made (:func:`ibrl.agents.usm_ks.screen`)."""
        return screen(self.significance)

    def ks_tests(self, chain, leaf: int, value: np.ndarray | None = None) -> list[tuple[float, int, int]]:
        """``[(p-value, fringe node, action), ...]``: the scipy tests :meth:`check` makes on ``leaf``.

        For each action, every fringe node whose sample (its instances
        followed by the action) holds ``min_samples`` and is not the leaf's
        whole sample is compared with the leaf's sample; the pairs that are
        certainly not significant (below :meth:`screen`, or by the compiled
        pre-screen of :func:`ibrl.agents.usm_ks.candidates`) are left out.
        ``value``: ``np.asarray(self.value)``, when the caller has it already.
        """
        return leaf_tests(self, chain, [leaf], value)[0]

    def check(self, chain) -> list[int]:
        """Test the leaves that gained transitions since the last check; promote; returns the leaves split.

        The leaves are taken in the order they gained transitions; a
        promotion moves values, so the leaves after it are tested again.
        """
        split, pending = [], list(self.touched)
        self.touched = {}
        while pending:
            pending = [leaf for leaf in pending if self.kind[leaf] == LEAF]
            for j, tests in enumerate(leaf_tests(self, chain, pending)):
                if tests and (best := min(tests))[0] < self.significance:
                    self.promote(chain, pending[j], best[1])
                    split.append(pending[j])
                    pending = pending[j + 1:]
                    break
            else:
                pending = []
        return split

    def promote(self, chain, leaf: int, node: int) -> None:
        """Make fringe ``node``'s distinction real: ``leaf`` and the nodes down to ``node``'s parent become internal."""
        path = []
        while node != leaf:
            path.append((self.symbol[node], self.level[node]))
            node = self.parent[node]
        path.reverse()
        members = self.members[leaf]
        inside = set(members)
        n_actions = self.n_actions
        # the transitions into the leaf from outside it lose their target
        for key in self.predecessors[leaf]:
            source, action = divmod(key, n_actions)
            if source != leaf:
                del self.successors[source][action][leaf]
        for action in range(n_actions):
            for target in self.successors[leaf][action]:
                if target != leaf:
                    del self.predecessors[target][leaf * n_actions + action]
        for old in [leaf] + self.fringe[leaf]:
            if old != leaf:
                self.kind[old] = DEAD
                self.by_action[old] = None
            self.children[old] = {}
        self.kind[leaf] = INTERNAL
        for column in (self.members, self.by_action, self.fringe, self.q, self.count, self.reward_sum,
                       self.successors, self.predecessors):
            column[leaf] = None
        old_value, self.value[leaf], self.leaf_above[leaf] = self.value[leaf], 0.0, -1
        at = leaf
        for symbol, level in path[:-1]:
            at = self._new_node(at, symbol, INTERNAL, level)
        for t in members:
            self.fringe_of[t] = -1
            self._deposit(t, leaf)
        new_leaves = dict.fromkeys(int(self.leaf_of[t]) for t in members)
        for new in new_leaves:
            self.value[new] = self.propagated[new] = old_value
        # recount: transitions out of the members, and into them from outside
        actions, rewards, terminals = self.action, chain.rewards_buf, chain.terminal_buf
        for t in members:
            if self.linked[t]:
                self.linked[t] = False
                self._link(t, actions[t + 1], float(rewards[t + 1]), bool(terminals[t + 1]))
            if actions[t] != -1 and self.linked[t - 1] and (t - 1) not in inside:
                source = int(self.leaf_of[t - 1])
                self._add_successor(source, actions[t], int(self.leaf_of[t]), 1)
                self._push(source * n_actions + actions[t], math.inf)
        for new in new_leaves:
            for action in range(n_actions):
                self._push(new * n_actions + action, math.inf)
        self.promotions += 1
        self._sweep(max(self.sweeps, 4 * n_actions * len(new_leaves)))

    def nbytes(self) -> int:
        """Bytes of the per-instance arrays (the Python lists are not counted)."""
        return self.leaf_of.nbytes + self.fringe_of.nbytes + self.linked.nbytes
