"""Model-Free Episodic Control (Blundell et al. 2016): remember the best return seen from each state.

Per action ``a`` a table ``Q_EC(., a)`` holds pairs (embedding, best
discounted return seen after taking ``a`` there).  The value of a state is
read from it:

* exact hit (the embedding is stored): the stored value;
* otherwise: the mean value of the ``k`` nearest stored embeddings
  (Euclidean; fewer if the table holds fewer);
* empty table: ``fallback`` (optimistic by default, so every action gets
  tried).

At the end of every episode each visited ``(state, action)`` gets its
discounted return ``R_t``; a stored pair takes ``max(stored, R_t)``, a new
one is inserted, evicting the least recently used entry (read as a
neighbour or hit, or written) when the table is full.  A *terminated*
episode's returns end at its last reward.  A *truncated* one (a time limit:
the task went on) bootstraps its last return from the value of the state it
was cut in, ``max_a Q_EC(s_T, a)`` over the actions whose table holds a row
(``truncation="bootstrap"``, the default): the fallback of an empty table
is an optimism for choosing actions, not an estimate of a return, and with
no table filled yet the bootstrap is 0.  Without it (``"terminal"``, how
MFEC wrote every episode before) a cut episode's last states read as if the
task ended there: on Acrobot-v1 (-1 a step, cut at 500) the last steps of
every failed episode get returns near -1, the best values the task can pay.

The embedding is the encoded observation (its ``Box`` features put in
robust standard deviations by ``obs_scale``, see
:class:`ibrl.core.encoders.ScalingEncoder`), or, when the observation has
more than ``projection_above`` features, a fixed Gaussian random projection
to ``projection_dim`` (seeded by ``seed``).  Neighbours come from a
:class:`ECTable`'s k-d trees (:mod:`ibrl.metrics.neighbour_index`), built over
blocks of entries and merged geometrically, plus a brute-force scan of the
entries written since: exact.

Windows (``window = k > 1``): the embedding is the point of the last ``k``
instances of the episode (observations, their changes, the actions that
led into them; :class:`ibrl.metrics.window_embedding.WindowEmbedding`),
in the units of a running robust scale learned on the windows, projected
when wider than ``projection_above``.  An episode's keys are mapped when its
returns are written.  The scale (:class:`ibrl.core.running_scale.RunningScale`)
is learned over a warm-up of ``scale_warmup`` windows and then, by default
(``scale_refresh="doubling"``), recomputed at ``2, 4, 8, ...`` times the
warm-up from a sample of the whole stream; the tables keep every row's raw
window beside its key, and at the end of the warm-up and at each refresh
every key is mapped again in the new units (the trees are rebuilt).  Why:
the warm-up windows come from the first, short episodes of near-random
play, where the cart barely moves, so their scale overweighs the cart
position against what the later, balancing episodes' spread gives it, and
the neighbours then match the cart and not the pole (the figures: the
continuous results page, "Units that follow the stream").  ``"frozen"``
(how windowed MFEC ran before) keeps the warm-up's units for good and
stores the rows of the episodes that end during the warm-up in warm-up
units.  Windows make a partially observable task whose state a short
history recovers (POPGym's PositionOnlyCartPole) look Markov to the tables.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ibrl.agents.base import BaseAgent
from ibrl.agents.policies import EpsilonGreedy
from ibrl.agents.updates import _check_gamma
from ibrl.core.errors import ConfigError
from ibrl.core.state_io import state_class
from ibrl.metrics import kdtree
from ibrl.metrics.neighbour_index import BACKENDS, PAD, TreeBlocks, sq_dist
from ibrl.metrics.window_embedding import WindowEmbedding, check_window_params

#: how an episode cut by a time limit writes its returns (MFECAgent's ``truncation``)
TRUNCATIONS = ("bootstrap", "terminal")


@state_class
class ECTable:
    """One action's episodic table: at most ``capacity`` (embedding, value) rows, LRU eviction, exact kNN.

    Rows ``[0, size)`` are live; with ``raw_dim > 0`` each row also keeps a
    raw vector (``raw``, ``(size, raw_dim)``: what the key was mapped from),
    so that :meth:`rekey` can map every key again when the units change.
    Trees index blocks of the rows
    (:class:`~ibrl.metrics.neighbour_index.TreeBlocks`: built as rows are
    appended, merged geometrically); rows overwritten since their block was
    built are *dirty*: the trees skip them, and they are scanned by brute
    force with the rows past the newest block, so :meth:`knn` is exact.
    When the dirty rows outnumber ``max(tail, 4 sqrt(size))`` every tree is
    rebuilt.  The trees and the exact-hit dictionary are caches:
    ``__getstate__`` drops them and they are rebuilt when next needed.
    """

    #: a table loaded from a state file written before raw rows existed keeps none
    raw_dim = 0
    raw = None

    def __init__(self, dim: int, capacity: int, backend: str = "auto", tail: int = 256, growth: float = 4.0,
                 raw_dim: int = 0):
        self.dim, self.capacity, self.backend = dim, capacity, backend
        self.tail, self.growth = tail, growth
        self.raw_dim = int(raw_dim)
        self.keys = np.zeros((min(capacity, 1024), dim))
        self.raw = np.zeros((self.keys.shape[0], self.raw_dim)) if self.raw_dim else None
        self.values = np.zeros(self.keys.shape[0])
        self.last_used = np.zeros(self.keys.shape[0], dtype=np.int64)
        self.size = 0
        self._rows: dict[bytes, int] | None = {}
        self._blocks = TreeBlocks(backend, tail, growth)
        self._dirty = np.zeros(self.keys.shape[0], dtype=bool)
        self._dirty_rows = np.zeros(self.keys.shape[0], dtype=np.int64)  # the first _n_dirty are the dirty rows
        self._n_dirty = 0

    def __getstate__(self) -> dict:
        return {**self.__dict__, "_rows": None}  # the exact-hit dictionary (bytes keys) is rebuilt from keys

    def __len__(self) -> int:
        return self.size

    def _hits(self) -> dict[bytes, int]:
        if self._rows is None:
            self._rows = {self.keys[row].tobytes(): row for row in range(self.size)}
        return self._rows

    def lookup(self, key: np.ndarray) -> int | None:
        """Row of an exact hit, or None."""
        return self._hits().get(key.tobytes())

    def _read(self, a: int, b: int) -> np.ndarray:
        return self.keys[a:b]

    def knn(self, key: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """``(rows, sq)`` of the ``min(k, size)`` nearest live rows to ``key``, nearest first (ties: lower row first).

        ``sq`` is :func:`~ibrl.metrics.neighbour_index.sq_dist` of those rows.
        """
        key = np.ascontiguousarray(key, dtype=np.float64)
        rows = self.neighbours(key, k)
        return rows, sq_dist(self.keys[rows], key)

    def neighbours(self, key: np.ndarray, k: int) -> np.ndarray:
        """The rows of :meth:`knn` without their distances (what a value read needs): int64, nearest first."""
        n = self.size
        k = min(k, n)
        if k == 0:
            return np.empty(0, dtype=np.int64)
        key = np.ascontiguousarray(key, dtype=np.float64)
        blocks = self._blocks
        if blocks.impl == "numba":
            if self._n_dirty > max(self.tail, 4.0 * math.sqrt(n)):
                blocks.clear()
                self._clean(0)
            if blocks.due(n):
                self._clean(blocks.absorb(self._read, 0, n))
            rows, exact = self._propose_compiled(key, k)
            if exact:
                return rows
        else:  # the reference: every live row (the trees are built once the compiled path answers)
            rows = np.arange(n, dtype=np.int64)
        sq = sq_dist(self.keys[rows], key)  # the exact floats: the trees only proposed
        if rows.shape[0] > 4 * k:  # many scanned rows: keep those within the k-th distance before the exact sort
            near = sq <= np.partition(sq, k - 1)[k - 1]
            rows, sq = rows[near], sq[near]
        return rows[np.lexsort((rows, sq))[:k]]

    def _propose_compiled(self, key: np.ndarray, k: int) -> tuple[np.ndarray, bool]:
        """``(rows, exact)``: the compiled top ``k + 1`` (one list over every tree, dirty row and tail row).

        Its sums may differ from :func:`sq_dist`'s in the last bits, which
        can reorder only sums within a relative 1e-9 of each other.  If each
        of the ``k + 1`` exceeds the one before by more (no near tie), its
        first ``k`` are the exact answer, in the exact order: ``exact`` is
        True.  Otherwise the rows proposed are every row within the padded
        ``k``-th sum, to be ranked by :func:`sq_dist` (``exact`` False).
        """
        blocks, n, dirty = self._blocks, self.size, self._dirty
        kk = min(k + 1, n)
        best_sq, best_row, count = np.empty(kk), np.empty(kk, dtype=np.int64), 0
        for block in blocks.blocks:
            tree = block[3] if block[3] is not None else blocks.tree(block)
            count = tree.knn_into(key, dirty[block[0] : block[1]], block[0], best_sq, best_row, count)
        if self._n_dirty:
            count = kdtree.rows_knn_into(self.keys, self._dirty_rows[: self._n_dirty], key, best_sq, best_row, count)
        if n > blocks.covered:
            count = kdtree.scan_knn_into(self.keys[blocks.covered : n], key, blocks.covered, best_sq, best_row, count)
        if kdtree.separated(best_sq, count, PAD):
            return best_row[:k], True
        bound = best_sq[k - 1] * PAD
        cand = []
        for block in blocks.blocks:
            rows = block[3].propose_radius(key, bound) + block[0]
            cand.append(rows[~dirty[rows]] if self._n_dirty else rows)
        if self._n_dirty:
            cand.append(self._dirty_rows[: self._n_dirty])
        cand.append(np.arange(blocks.covered, n, dtype=np.int64))
        return np.concatenate(cand), False

    def _clean(self, start: int) -> None:
        """Rows from ``start`` on were just put in a fresh tree: they are no longer dirty."""
        if self._n_dirty:
            rows = self._dirty_rows[: self._n_dirty]
            keep = rows[rows < start]
            self._dirty[rows[rows >= start]] = False
            self._dirty_rows[: keep.shape[0]] = keep
            self._n_dirty = keep.shape[0]

    def _mark(self, row: int) -> None:
        if row < self._blocks.covered and not self._dirty[row]:
            self._dirty[row] = True
            self._dirty_rows[self._n_dirty] = row
            self._n_dirty += 1

    def write(self, key: np.ndarray, value: float, clock: int, raw: np.ndarray | None = None) -> None:
        """``max`` into an exact hit, else insert (evicting the least recently used row when full).

        ``raw`` (``(raw_dim,)``, required when ``raw_dim > 0``) is stored with
        an inserted row; an exact hit keeps its own (the same key).
        """
        if self.raw_dim and raw is None:
            raise ConfigError(f"mfec table: a table with raw rows (raw_dim {self.raw_dim}) needs the raw vector of each write")
        raw_bytes = key.tobytes()
        hits = self._hits()
        row = hits.get(raw_bytes)
        if row is not None:
            if value > self.values[row]:
                self.values[row] = value
            self.last_used[row] = clock
            return
        if self.size < self.capacity:
            if self.size == self.keys.shape[0]:
                grow = min(self.capacity, 2 * self.size) - self.size
                self.keys = np.concatenate([self.keys, np.zeros((grow, self.dim))])
                self.values = np.concatenate([self.values, np.zeros(grow)])
                self.last_used = np.concatenate([self.last_used, np.zeros(grow, dtype=np.int64)])
                if self.raw_dim:
                    self.raw = np.concatenate([self.raw, np.zeros((grow, self.raw_dim))])
                self._dirty = np.concatenate([self._dirty, np.zeros(grow, dtype=bool)])
                self._dirty_rows = np.concatenate([self._dirty_rows, np.zeros(grow, dtype=np.int64)])
            row = self.size
            self.size += 1
        else:
            row = int(np.argmin(self.last_used[: self.size]))
            del hits[self.keys[row].tobytes()]
            self._mark(row)
        self.keys[row] = key
        if self.raw_dim:
            self.raw[row] = raw
        self.values[row] = value
        self.last_used[row] = clock
        hits[raw_bytes] = row

    def rekey(self, keys: np.ndarray) -> None:
        """Replace the live rows' keys by ``keys`` (``(size, dim)``; values and use clocks kept), dropping the trees.

        For a change of units: the caller maps :attr:`raw` anew.  The trees and
        the exact-hit dictionary are rebuilt when next needed (were two keys
        to coincide in the new units, a hit finds one of them).
        """
        keys = np.asarray(keys, dtype=np.float64)
        if keys.shape != (self.size, self.dim):
            raise ConfigError(f"mfec table: rekey needs ({self.size}, {self.dim}) keys, got shape {keys.shape}")
        self.keys[: self.size] = keys
        self._blocks.clear()
        self._clean(0)
        self._rows = None

    def nbytes(self) -> int:
        return (self.keys.nbytes + (0 if self.raw is None else self.raw.nbytes) + self.values.nbytes + self.last_used.nbytes + self._dirty.nbytes
                + self._dirty_rows.nbytes + self._blocks.nbytes())


class MFECAgent(BaseAgent):
    """Model-Free Episodic Control (see the module docstring for the algorithm).

    Parameters
    ----------
    observation_space, action_space:
        The env's spaces; actions ``Discrete``.
    k:
        Neighbours averaged for a state not stored (int >= 1).
    gamma:
        Discount of the returns written at episode end, in [0, 1].
    epsilon:
        Exploration rate of the epsilon-greedy policy, in [0, 1].
    capacity:
        Rows per action table (int >= 1); least recently used evicted.
    fallback:
        Value of every action whose table is empty (finite float; high is
        optimistic).
    obs_scale:
        Units of ``Box`` features (``"robust"``, ``"bounds"`` or ``None``
        for raw; :class:`ibrl.core.encoders.ScalingEncoder`).  The defaults
        (raw observation, ``k`` 21) were chosen on CartPole-v1 seeds
        100-119: robust scaling gave 194 against 248 greedy return at 20k
        steps (seeds 100-109), ``k`` 11 gave 227 against 266 (seeds 100-119).
    projection_above, projection_dim:
        Observations (or windows) wider than ``projection_above`` features
        are embedded by a fixed Gaussian random projection to ``projection_dim``.
    window:
        Instances per key (int >= 1; 1: the observation alone, as MFEC).
    window_decay, action_weight, differences, scale_warmup:
        The window's lag weights (lag ``j`` weighs ``window_decay ** j`` in
        squared distance), the one-hot actions' weight, changes instead of
        lagged observations, and the running scale's warm-up (windows
        only; see :class:`ibrl.metrics.window_embedding.WindowEmbedding`).
    scale_refresh:
        The windows' running scale after its warm-up: ``"doubling"``
        (recomputed at 2, 4, 8, ... times the warm-up, every stored key mapped
        again; see the module docstring) or ``"frozen"`` (windows only).
    explore_hold:
        Mean length of an exploratory action's hold (int >= 1; 1: plain
        epsilon-greedy).  Above 1, a training step that is not already
        holding explores with probability ``epsilon`` by drawing a random
        action and a duration uniform in ``1 .. 2 explore_hold - 1``, and
        plays that action for that many steps (temporally extended
        epsilon-greedy, Dabney et al. 2021); the other steps are greedy.
        Meant for tasks that pay for pumping energy (Acrobot-v1), where a
        held random action reaches the goal far more often than a per-step
        one; what it measured there is on the continuous results page
        (docs/results/continuous/README.md).  Training only: evaluations
        are greedy, and a non-greedy rollout explores per step.
    truncation:
        How an episode cut by a time limit writes its returns: ``"bootstrap"``
        (from the cut state's value, see the module docstring) or
        ``"terminal"`` (as if the episode had ended there).
    seed:
        Seeds the policy and the projection.

    Raises
    ------
    ConfigError
        Naming the first invalid parameter.
    """

    #: an agent loaded from a state file written before ``truncation`` existed goes on with the rule it ran
    truncation = "terminal"
    #: likewise for ``scale_refresh``: windowed MFEC froze its scale after the warm-up
    scale_refresh = "frozen"
    #: and for ``explore_hold``: per-step epsilon-greedy
    explore_hold = 1
    _hold_action, _hold_left = 0, 0

    def __init__(self, observation_space: Any, action_space: Any, k: int = 21, gamma: float = 0.99,
                 epsilon: float = 0.05, capacity: int = 100_000, fallback: float = 1000.0,
                 obs_scale: str | None = None, projection_above: int = 64, projection_dim: int = 32,
                 window: int = 1, window_decay: float = 1.0, action_weight: float = 0.5, differences: bool = True,
                 scale_warmup: int = 500, scale_refresh: str = "doubling", explore_hold: int = 1,
                 truncation: str = "bootstrap", seed: int | None = None):
        self.observation_space = observation_space
        self.action_space = action_space
        self.k = k
        self.gamma = gamma
        self.epsilon = epsilon
        self.capacity = capacity
        self.fallback = fallback
        self.obs_scale = obs_scale
        self.projection_above = projection_above
        self.projection_dim = projection_dim
        self.window = window
        self.window_decay = window_decay
        self.action_weight = action_weight
        self.differences = differences
        self.scale_warmup = scale_warmup
        self.scale_refresh = scale_refresh
        self.explore_hold = explore_hold
        self.truncation = truncation
        self.seed = seed
        if truncation not in TRUNCATIONS:
            raise ConfigError(f"mfec: truncation must be one of {', '.join(map(repr, TRUNCATIONS))}, got {truncation!r}")
        check_window_params("mfec", window, window_decay, action_weight, 0.0, "running", scale_warmup,
                            scale_refresh, projection_above, projection_dim)
        if not isinstance(differences, (bool, np.bool_)):
            raise ConfigError(f"mfec: differences must be true or false, got {differences!r}")
        for name in ("k", "capacity", "projection_above", "projection_dim", "explore_hold"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ConfigError(f"mfec: {name} must be an integer >= 1, got {value!r}")
        _check_gamma(gamma)
        if not (isinstance(fallback, (int, float)) and not isinstance(fallback, bool) and math.isfinite(fallback)):
            raise ConfigError(f"mfec: fallback must be a finite number, got {fallback!r}")
        self._setup(observation_space, action_space, seed, obs_scale=obs_scale)
        self.policy = EpsilonGreedy(epsilon)
        self.policy.validate()
        self.policy.seed(seed)
        n = self.encoder.n_features
        self._projection = None
        self._window = None
        if window > 1:
            self._window = WindowEmbedding(n, self.n_actions, int(window), window_decay, bool(differences),
                                           action_weight, 0.0, "running", int(scale_warmup), scale_refresh,
                                           projection_above, projection_dim,
                                           0 if seed is None else seed + 7_919)
            dim = self._window.dim
        else:
            if n > projection_above:
                rng = np.random.default_rng(None if seed is None else seed + 7_919)
                self._projection = rng.normal(0.0, 1.0 / math.sqrt(projection_dim), size=(n, projection_dim))
            dim = projection_dim if self._projection is not None else n
        self._recent: list[tuple[np.ndarray, int, float]] = []  # the episode's last instances, newest first
        # a refreshed scale maps every stored key again: the tables keep the raw windows
        raw_dim = self._window.width if self._window is not None and scale_refresh == "doubling" else 0
        self.tables = [ECTable(dim, int(capacity), raw_dim=raw_dim) for _ in range(self.n_actions)]
        self._clock = 0
        self._episode: list[tuple[np.ndarray, int]] = []
        self._rewards: list[float] = []
        self._key: np.ndarray | None = None
        self._q = np.zeros(self.n_actions)

    # ------------------------------------------------------------ values
    def embed(self, obs: Any, action: int = -1, reward: float = 0.0) -> np.ndarray:
        """The key of ``obs`` reached by ``action`` (-1: an episode's first): float64 ``(dim,)`` (validated by the encoder).

        With a window, ``obs`` joins the episode's recent instances and the
        key is the window's point; what :meth:`_write_episode` stores is the
        raw window, mapped when written.
        """
        key, self._recent, raw = self._embed_into(self._recent, obs, action, reward, learn=True)
        if raw is not None:
            self._raw_key = raw
        return key

    def _embed_into(self, recent: list, obs: Any, action: int, reward: float, learn: bool) -> tuple:
        """``(key, recent, raw window or None)``: :meth:`embed` on the instances ``recent`` (newest first).

        ``learn=False`` (a rollout): neither the encoder nor the window's
        running scale learn from ``obs``.
        """
        x = self.encoder.encode(obs, learn=learn).astype(np.float64)
        if self._window is None:
            return (x if self._projection is None else x @ self._projection), recent, None
        if action < 0:
            recent = []
        recent.insert(0, (x, int(action), float(reward)))
        del recent[self._window.window:]
        raw = self._window.raw(np.stack([r[0] for r in recent]), np.array([r[1] for r in recent]),
                               np.array([r[2] for r in recent]))
        if learn and self._window.observe(raw) and self._window.settled and self._rekeys():
            for table in self.tables:  # new units (the warm-up's end or a refresh): map every stored key again
                if table.size:
                    table.rekey(self._window.points(table.raw[: table.size]))
        return self._window.points(raw), recent, raw

    def _rekeys(self) -> bool:
        """Whether the tables follow the window scale's changes (they keep raw windows: ``scale_refresh="doubling"``)."""
        return bool(self.tables and self.tables[0].raw_dim)

    def values_of(self, key: np.ndarray, mark: bool = True) -> np.ndarray:
        """``Q_EC(key, a)`` for every action (float64 ``(n_actions,)``); marks the rows read as used (``mark=False``: a rollout's read)."""
        if mark:
            self._clock += 1
        q = np.empty(self.n_actions)
        for a, table in enumerate(self.tables):
            row = table.lookup(key)
            if row is not None:
                q[a] = table.values[row]
                if mark:
                    table.last_used[row] = self._clock
            elif table.size == 0:
                q[a] = float(self.fallback)
            else:
                rows = table.neighbours(key, self.k)
                q[a] = float(table.values[rows].mean())
                if mark:
                    table.last_used[rows] = self._clock
        return q

    # ------------------------------------------------------------ rollouts
    def _rollout_memory(self) -> list:
        return []  # the rollout's own recent instances (a window's), newest first

    def _rollout_needs_reward(self) -> bool:
        return False  # the window keys carry no reward (reward weight 0)

    def _rollout_act(self, state, obs, action, reward, info, greedy, done=False) -> int:
        """A value read of the rollout's key: no row is written or marked used.

        (The tables' k-d trees may absorb rows they had not indexed yet, as
        the next training read would: a cache, the values read are the same.)
        """
        key, state.memory, _ = self._embed_into(state.memory, obs, action, reward, learn=False)
        q = self.values_of(key, mark=False)
        if done:
            return int(np.argmax(q))
        return state.policy.select(q, greedy)

    def action_values(self) -> np.ndarray:
        """``Q_EC`` of the current observation (a copy)."""
        return self._q.copy()

    # ------------------------------------------------------------ protocol
    def _act(self, key: np.ndarray) -> int:
        self._key = key if self._window is None else self._raw_key
        self._q = self.values_of(key)
        if self.explore_hold > 1 and not self.greedy:
            self._proposed = self._held_or_greedy()
        else:
            self._proposed = self.policy.select(self._q, self.greedy)
        return self._proposed

    def _held_or_greedy(self) -> int:
        """Temporally extended epsilon-greedy (``explore_hold > 1``): go on with a held random action, start one, or play greedy."""
        if self._hold_left > 0:
            self._hold_left -= 1
            return self._hold_action
        rng = self.policy.rng
        if self.epsilon and rng.random() < self.epsilon:
            self._hold_action = int(rng.integers(self.n_actions))
            self._hold_left = int(rng.integers(1, 2 * int(self.explore_hold))) - 1  # this step is the first
            return self._hold_action
        return self.policy.greedy_action(self._q)

    def begin_episode(self, obs: Any, info: dict | None = None) -> int:
        """Start an episode (an unfinished one is dropped unwritten) and return the first action."""
        self._episode, self._rewards = [], []
        self._hold_left = 0  # a hold ends with its episode
        return self._act(self.embed(obs))

    def step(self, obs: Any, reward: float, terminated: bool, truncated: bool, executed_action: int | None = None,
             info: dict | None = None) -> int:
        """Record ``(previous state, executed action, reward)``; at an episode's end write its returns."""
        action = self._check_executed(executed_action)
        reward = self._check_reward(reward)
        key = self.embed(obs, action, reward)
        self._episode.append((self._key, action))
        self._rewards.append(reward)
        if terminated or truncated:
            if self.learning:
                cut = truncated and not terminated and self.truncation == "bootstrap"
                self._write_episode(self.bootstrap_value(key) if cut else 0.0)
            self._episode, self._rewards = [], []
            self._key = key if self._window is None else self._raw_key
            self._q = self.values_of(key)
            self._proposed = None
            return int(np.argmax(self._q))
        return self._act(key)

    def bootstrap_value(self, key: np.ndarray) -> float:
        """``max_a Q_EC(key, a)`` over the actions whose table holds a row; marks nothing used.

        What a truncated episode's last return bootstraps from: the fallback
        of an empty table is left out (it values untried actions, and a
        stored return is kept by ``max``: an optimistic bootstrap would stay).
        """
        filled = [a for a, table in enumerate(self.tables) if table.size]
        if not filled:
            return 0.0
        q = self.values_of(key, mark=False)
        return float(max(q[a] for a in filled))

    def _write_episode(self, bootstrap: float = 0.0) -> None:
        """Write the episode's returns, the last one ``reward + gamma * bootstrap`` (0: the episode ended)."""
        ret = float(bootstrap)
        raws = [key for key, _ in self._episode]
        keys = raws
        if self._window is not None and keys:  # raw windows, mapped in the current units
            keys = list(self._window.points(np.stack(raws)))
        keep_raw = self._rekeys()
        for key, raw, (_, action), reward in zip(reversed(keys), reversed(raws), reversed(self._episode),
                                                 reversed(self._rewards)):
            ret = reward + self.gamma * ret
            self._clock += 1
            self.tables[action].write(key, ret, self._clock, raw if keep_raw else None)

    def learn_from_suppressed(self, action: int, reward: float) -> None:
        """A reflex vetoed ``action`` in the previous state: write ``reward`` as its return there (by max, as any return)."""
        action = self._check_executed(action)
        reward = self._check_reward(reward)
        if self.learning and self._episode:
            self._clock += 1
            key = self._episode[-1][0]
            self.tables[action].write(key if self._window is None else self._window.points(key), reward, self._clock,
                                      key if self._rekeys() else None)

    def nbytes(self) -> int:
        """Bytes of the tables' arrays."""
        return sum(t.nbytes() for t in self.tables)


__all__ = ["MFECAgent", "ECTable", "BACKENDS"]
