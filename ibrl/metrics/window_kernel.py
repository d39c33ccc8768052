"""``window_rbf``: a compact Gaussian kernel on window vectors, the last ``window`` instances as one point.

    d(i, t) = exp(-||z_i - z_t||^2 / (2 h(t)^2)) * [a_i == a_t]     if ||z_i - z_t|| <= cutoff * h(t), else 0

where ``z_u`` is the point of instance ``u``'s window (its last ``window``
instances: observations, actions, optionally rewards;
:class:`~ibrl.metrics.window_embedding.WindowEmbedding`), and the action
factor is dropped with ``match_action=False``.

How it differs from ``rbf`` with ``horizon > 1``.  ``rbf`` *adds* one
Gaussian per aligned lag, ``sum_j decay^j k(i-j, t-j)``: a candidate that
matches the present but not the past still scores ``k(i, t)``.  Here the
lags are *multiplied* (one Gaussian of the summed squared distances, lag
``j`` weighted ``decay^j``): a candidate must match the whole window, so
two positions that agree but were reached at different velocities are
far apart.  This is the WNNM idea (similarity over the recent history,
recent lags weighing more) in continuous form.

Units and speed.  Window vectors get their own running robust scale
(``scale="running"``, :class:`~ibrl.core.running_scale.RunningScale`
over the raw windows), so ``bandwidth`` is in robust standard deviations
of each coordinate (of the velocity as much as of the position).  The
metric is its parameters; its bound state's scratch (:class:`WindowScratch`)
keeps the embedding with its running scale, every held instance's raw
window and point, and the exact
:class:`~ibrl.metrics.neighbour_index.RadiusIndex` over the points that
finds a step's candidates.
While the scale warms up (its first ``scale_warmup`` windows) every
step's units differ, so the held points are all recomputed and scanned
(O(warm-up) a step, for the warm-up only); at each later change of units
(``scale_refresh="doubling"``: at ``2^j * scale_warmup`` windows) the points
are recomputed and the index rebuilt, O(N) at ``N = 2^j * scale_warmup``,
amortised O(1) a step.  The brute-force reference rebuilds every window
from the chain itself and gives the same scores, bit for bit.

Eviction.  A window is read when its instance is appended, so with a
``capacity`` >= ``window`` a held instance keeps the window it had in the
unbounded chain (the reference is then the unbounded twin's).

Parameters (ConfigError at construction): ``window`` int >= 1;
``bandwidth`` > 0; ``cutoff`` > 0 (in bandwidths); ``shrink`` in [0, 1]
(``h(t) = bandwidth * min(1, 1000 / (t + 1)) ** shrink``, as ``rbf``) or
``"auto"``, the default: ``1 / dim`` for points ``dim`` wide, which keeps a
step's expected number of candidates flat as the chain grows when the
points fill all ``dim`` coordinates (a fixed reach holds a fixed fraction
of the chain, so its step cost grows with it); windows of a
lower-dimensional state lie near a thinner set, so their candidates still
grow, and a larger number shrinks faster (other neighbours, other results);
``decay`` in (0, 1]; ``differences``, ``match_action``, ``include_current``
bools; ``action_weight``, ``reward_weight`` >= 0; ``scale`` ``"running"``
or None; ``scale_warmup`` int >= 1; ``scale_refresh`` ``"frozen"`` or
``"doubling"``; ``projection_above``, ``projection_dim`` ints >= 1;
``projection_seed`` int.
"""

from __future__ import annotations

import math

import numpy as np

from ibrl.core.errors import ConfigError
from ibrl.core.protocols import Neighbourhood
from ibrl.core.selection import select_top_k
from ibrl.core.state_io import state_class
from ibrl.metrics.base import _EMPTY_IDS, _EMPTY_VALS, HistoryMetric, HistoryState, _check_flag, _is_number
from ibrl.metrics.kernel import gaussian, gaussian_in_reach
from ibrl.metrics.neighbour_index import RadiusIndex, sq_dist
from ibrl.metrics.window_embedding import WindowEmbedding, check_window_params


class WindowRBFMetric(HistoryMetric):
    """Compact Gaussian kernel on window vectors (see the module docstring)."""

    #: index tuning (not parameters: they change the cost, never the scores); see RadiusIndex
    index_backend = "auto"
    index_tail = 256
    index_growth = 4.0
    #: instances before the bandwidth starts to shrink (as RBFMetric)
    SHRINK_FROM = 1000.0

    def __init__(self, window: int = 2, bandwidth: float = 0.5, cutoff: float = 3.0, shrink: float | str = "auto",
                 decay: float = 1.0, differences: bool = True, action_weight: float = 0.5,
                 reward_weight: float = 0.0, match_action: bool = True, scale: str | None = "running",
                 scale_warmup: int = 500, scale_refresh: str = "frozen", projection_above: int = 64,
                 projection_dim: int = 32, projection_seed: int = 0, include_current: bool = True):
        self.window = window
        self.bandwidth = bandwidth
        self.cutoff = cutoff
        self.shrink = shrink
        self.decay = decay
        self.differences = differences
        self.action_weight = action_weight
        self.reward_weight = reward_weight
        self.match_action = match_action
        self.scale = scale
        self.scale_warmup = scale_warmup
        self.scale_refresh = scale_refresh
        self.projection_above = projection_above
        self.projection_dim = projection_dim
        self.projection_seed = projection_seed
        self.include_current = include_current

    def validate(self) -> None:
        super().validate()
        name = "window_rbf"
        check_window_params(name, self.window, self.decay, self.action_weight, self.reward_weight, self.scale,
                            self.scale_warmup, self.scale_refresh, self.projection_above, self.projection_dim)
        for pname in ("bandwidth", "cutoff"):
            value = getattr(self, pname)
            if not (_is_number(value) and value > 0 and math.isfinite(value)):
                raise ConfigError(f"{name}: {pname} must be a positive number, got {value!r}")
        if self.shrink != "auto" and not (_is_number(self.shrink) and 0 <= self.shrink <= 1):
            raise ConfigError(f"{name}: shrink must be a number in [0, 1] or 'auto' (1 / the point's width), "
                              f"got {self.shrink!r}")
        if isinstance(self.projection_seed, bool) or not isinstance(self.projection_seed, (int, np.integer)):
            raise ConfigError(f"{name}: projection_seed must be an integer, got {self.projection_seed!r}")
        _check_flag(self, "differences")
        _check_flag(self, "match_action")

    def scores_are_positive(self) -> bool:
        return True

    def shrink_exponent(self, dim: int) -> float:
        """``shrink`` as a number for points ``dim`` wide: ``"auto"`` is ``1 / dim``."""
        return 1.0 / dim if self.shrink == "auto" else float(self.shrink)

    def width(self, t: int, dim: int) -> float:
        """The bandwidth at anchor time id ``t`` for points ``dim`` wide: ``bandwidth * min(1, SHRINK_FROM / (t + 1)) ** shrink``."""
        return float(self.bandwidth) * min(1.0, self.SHRINK_FROM / (t + 1.0)) ** self.shrink_exponent(dim)

    def make_embedding(self, chain) -> WindowEmbedding:
        """A fresh :class:`WindowEmbedding` for ``chain``'s features and actions, with this metric's parameters."""
        return WindowEmbedding(chain.n_features, chain.n_actions, self.window, self.decay, self.differences,
                               self.action_weight, self.reward_weight, self.scale, self.scale_warmup,
                               self.scale_refresh, self.projection_above, self.projection_dim, self.projection_seed)

    # ------------------------------------------------------------ the definition
    @staticmethod
    def _history(chain, t: int, window: int) -> np.ndarray:
        """Time ids ``t, t-1, ...`` of ``t``'s window within its episode (and the held chain), newest first."""
        ids = [t]
        while len(ids) < window and not chain.is_episode_start(ids[-1]) and ids[-1] - 1 >= chain.start:
            ids.append(ids[-1] - 1)
        return np.asarray(ids, dtype=np.int64)

    def raw_window(self, chain, embedding: WindowEmbedding, t: int) -> np.ndarray:
        """The raw window of ``t``, read from the chain (walking back at most ``window - 1`` instances)."""
        slots = chain.slot_of(self._history(chain, t, int(self.window)))
        return embedding.raw(chain.features_buf[slots], chain.actions_buf[slots].astype(np.int64),
                             chain.rewards_buf[slots])

    def _kernel(self, sq: np.ndarray, h: float) -> np.ndarray:
        return gaussian_in_reach(sq, h, float(self.cutoff))

    def _units(self, chain) -> WindowEmbedding:
        """The embedding in the units the definition at the newest instance reads: its running scale in this metric's state bound to ``chain`` (or a throw-away one)."""
        return self.bound_to(chain, attach=False).scratch.emb

    def reference_scores(self, chain) -> np.ndarray:
        """Brute force: every window rebuilt from the chain, mapped in the metric's current units, one kernel pass.

        The units are those the fast path reached (its running scale after
        the newest instance: the scale is part of the definition at ``t``).
        With ``include_current=False``, ``d'(i, t) = d(i-1, t-1)`` in the
        same units (0 where ``i`` or ``t`` opens an episode).
        """
        t, n = chain.newest, max(len(chain) - 1, 0)
        if n == 0:
            return np.zeros(0)
        emb = self._units(chain)
        ids = np.arange(chain.start, t + 1)
        pts = emb.points(np.stack([self.raw_window(chain, emb, int(u)) for u in ids]))
        acts = chain.actions_buf[chain.slot_of(ids)]
        if self.include_current:
            return self._match(pts, acts, t, emb.dim)
        out = np.zeros(n)
        if acts[-1] != -1 and n > 1:  # d(i - 1, t - 1) for i = start + 1 .. t - 1, none where i opens an episode
            out[1:] = self._match(pts[:-1], acts[:-1], t - 1, emb.dim) * (acts[1:-1] != -1)
        return out

    def _match(self, pts: np.ndarray, acts: np.ndarray, t: int, dim: int) -> np.ndarray:
        """``d(i, t)`` of every row but the last (the anchor ``t``) against the last, by one kernel pass."""
        k = self._kernel(sq_dist(pts[:-1], pts[-1]), self.width(t, dim))
        return k * (acts[:-1] == acts[-1]) if self.match_action else k

    def reference_score(self, chain, i: int, t: int) -> float:
        """``d(i, t)`` from the two windows read off the chain, in the metric's current units.

        For an anchor ``t`` older than the newest instance this equals what
        the fast path scored at ``t`` when the units did not change since
        (after the warm-up, between refreshes).
        """
        if self.match_action and chain.actions_buf[chain.slot_of(i)] != chain.actions_buf[chain.slot_of(t)]:
            return 0.0
        emb = self._units(chain)
        zi, zt = emb.points(np.stack([self.raw_window(chain, emb, i), self.raw_window(chain, emb, t)]))
        return float(self._kernel(sq_dist(zi[None, :], zt), self.width(t, emb.dim))[0])

    # ------------------------------------------------------------ fast path
    def start_chain(self, chain) -> "WindowScratch":
        return WindowScratch(self.make_embedding(chain), chain.capacity if chain.capacity is not None else 1024)

    @staticmethod
    def scratch_from_legacy(legacy: dict) -> "WindowScratch | None":
        """The scratch of a window_rbf saved with its running state in its own attributes (``_emb``, ``_raw``, ``_pts``, ``_index``), or None.

        Such a metric was saved before bound states, or as the private copy
        its bound state ran on (``HistoryState.worker``, until the state kept it).
        """
        if "_emb" not in legacy:
            return None
        scratch = WindowScratch.__new__(WindowScratch)
        scratch.emb, scratch.raw, scratch.pts, scratch.index = legacy["_emb"], legacy["_raw"], legacy["_pts"], legacy["_index"]
        return scratch

    @staticmethod
    def _held_slots(chain, lo: int, hi: int) -> np.ndarray | slice:
        cap = chain.capacity
        if cap is None:
            return slice(lo, hi)
        return np.arange(lo, hi) % cap

    def advance(self, chain, t: int, prev_ids: np.ndarray, prev_scores: np.ndarray,
                scratch: "WindowScratch") -> tuple[np.ndarray, np.ndarray]:
        self.take(chain, t, scratch)
        ids, sq = self.within(chain, t, scratch)
        if not ids.shape[0]:
            return _EMPTY_IDS, _EMPTY_VALS
        return ids, self.scores_of(sq, t, scratch)

    def take(self, chain, t: int, scratch: "WindowScratch") -> None:
        """Instance ``t``'s raw window and point into ``scratch``, the window fed to the running scale (no query).

        When the units change (every warm-up step, each refresh) every held
        point is mapped again and the index dropped (rebuilt once they settle).
        """
        emb, cap = scratch.emb, chain.capacity
        if cap is None:
            scratch.grow(t)
        s_t = t if cap is None else t % cap
        raw = self.raw_window(chain, emb, t)
        scratch.raw[s_t] = raw
        if emb.observe(raw) or not emb.settled:  # new units: every held point again (and a new index once settled)
            held = self._held_slots(chain, chain.start, t + 1)
            scratch.pts[held] = emb.points(scratch.raw[held])
            scratch.index = None
        else:
            scratch.pts[s_t] = emb.points(raw)

    def scores_of(self, sq: np.ndarray, t: int, scratch: "WindowScratch") -> np.ndarray:
        """The kernel values of squared distances ``sq`` (all within the reach) at anchor ``t``."""
        return gaussian(sq, self.width(t, scratch.emb.dim))

    def within(self, chain, t: int, scratch: "WindowScratch", radius: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(ids, sq)``: the candidates ``chain.start .. t - 1`` within ``radius`` of ``t``'s point, ids ascending.

        ``radius`` defaults to the reach ``cutoff * h(t)``; with
        ``match_action`` only candidates with ``t``'s action count.  ``t``
        is the newest instance :meth:`take` took; ``sq`` are the squared
        distances :func:`~ibrl.metrics.neighbour_index.sq_dist` gives.
        """
        lo, cap, emb = chain.start, chain.capacity, scratch.emb
        if t == lo:
            return _EMPTY_IDS, _EMPTY_VALS
        pts = scratch.pts
        s_t = t if cap is None else t % cap
        x = pts[s_t]
        if radius is None:
            radius = float(self.cutoff) * self.width(t, emb.dim)
        actions = chain.actions_buf
        if not emb.settled:  # warm-up: a plain scan of the few held points
            sq = sq_dist(pts[self._held_slots(chain, lo, t)], x)
            keep = sq <= radius * radius
            if self.match_action:
                keep &= actions[chain.slot_of(np.arange(lo, t))] == actions[s_t]
            return np.flatnonzero(keep) + lo, sq[keep]
        if scratch.index is None:
            scratch.index = RadiusIndex(self.index_backend, self.index_tail, self.index_growth)

        def read(a, b):  # points of time ids a .. b - 1: a view unless the ring wraps
            if cap is None:
                return pts[a:b]
            sa = a % cap
            return pts[sa : sa + b - a] if sa + b - a <= cap else pts[np.arange(a, b) % cap]

        if self.match_action:
            return scratch.index.query(read, x, radius, lo, t, actions, cap or 0, int(actions[s_t]))
        return scratch.index.query(read, x, radius, lo, t)

    # ------------------------------------------------------------ queries
    def uses_rewards(self) -> bool:
        return self.reward_weight > 0

    @property
    def query_keeps(self) -> int:
        return int(self.window)

    def query_advance(self, chain, query, prev_ids, prev_scores, scratch=None):
        """The rollout's window in the metric's current units (not fed to its scale) against every held point, by a scan.

        A scan, not the radius index (a query on it merges its tail into
        blocks); the points are the ones the step path stored.
        """
        floor, end = chain.start, chain.end
        if end - floor <= 0:
            return _EMPTY_IDS, _EMPTY_VALS
        emb = scratch.emb
        recent = query.episode[::-1]  # newest first, within the episode (a new episode empties it)
        raw = emb.raw(np.stack([f for _, f, _ in recent]), np.array([a for a, _, _ in recent], dtype=np.int64),
                      np.array([r for _, _, r in recent], dtype=np.float64))
        x = emb.points(raw)
        held = self._held_slots(chain, floor, end)
        k = self._kernel(sq_dist(scratch.pts[held], x), self.width(query.t, emb.dim))  # 0 out of reach
        if self.match_action:
            k = k * (chain.actions_buf[held] == recent[0][0])
        within = np.flatnonzero(k > 0)
        if not within.shape[0]:
            return _EMPTY_IDS, _EMPTY_VALS
        return within + floor, k[within]


@state_class
class WindowScratch:
    """window_rbf's running state on one chain (its bound state's scratch).

    ``emb``: the :class:`WindowEmbedding` (its running scale: the units);
    ``raw``, ``pts``: every held instance's raw window and point, by chain
    slot (grown by doubling on an unbounded chain); ``index``: the
    :class:`RadiusIndex` over the points, None until the units settle and
    after each change of units.
    """

    def __init__(self, emb: WindowEmbedding, size: int):
        self.emb = emb
        self.raw = np.zeros((size, emb.width))
        self.pts = np.zeros((size, emb.dim))
        self.index = None

    def grow(self, t: int) -> None:
        """Room for slot ``t`` (an unbounded chain's): the buffers doubled while they are too short."""
        if t >= self.raw.shape[0]:
            extra = self.raw.shape[0]
            self.raw = np.concatenate([self.raw, np.zeros((extra, self.raw.shape[1]))])
            self.pts = np.concatenate([self.pts, np.zeros((extra, self.pts.shape[1]))])

    def nbytes(self) -> int:
        """Bytes of the raw windows, the points and the index's block copies."""
        return self.raw.nbytes + self.pts.nbytes + (self.index.nbytes() if self.index is not None else 0)


@state_class
class WindowRBFState(HistoryState):
    """window_rbf bound to a chain, with an exact top-K shortcut (:class:`~ibrl.core.protocols.TopKCapable`).

    With ``include_current`` (the default) ``d_t`` does not depend on
    ``d_{t-1}``, so :meth:`push` only takes the new instance's window in
    (:meth:`WindowRBFMetric.take`) and the step's query waits for what is
    asked of that instance: :meth:`sparse_scores` runs the full query (once
    per instance), and :meth:`top_k` first asks the index for the
    candidates within a smaller radius ``r'``.  Those decide the selection
    when every pool holds ``k`` of them whose scores exceed the largest
    score a candidate beyond ``r'`` can have (padded by a relative 1e-9):
    the ``k`` best of each pool over every candidate within reach are then
    among them, ties included, and the selector's own function
    (:func:`~ibrl.core.selection.select_top_k`) on them gives the same
    neighbourhood.  Otherwise the full query answers.  ``r'`` is 1.5 times
    the farthest neighbour of the last answer, at most 0.8 of the reach
    (``near_sq``: its square; None, the full query only, after an answer
    with a pool short of ``k``), tried when the last full query returned
    more than :attr:`TRY_ABOVE` candidates per neighbour asked for: it
    changes the cost only.  With
    ``include_current=False`` every push scores at once, as the base does,
    and :meth:`top_k` declines.
    """

    pending = False  # the newest instance's query has not run (cur_ids / cur_vals are an older instance's)
    near_sq = None
    full_count = 0  # candidates the last full query returned
    #: a smaller radius is tried only when the last full query returned more than this many candidates per neighbour
    #: asked for (fewer: the full query costs little more than the try)
    TRY_ABOVE = 4

    def push(self) -> None:
        if not self.metric.include_current:
            HistoryState.push(self)
            return
        self.t += 1
        self.metric.take(self.chain, self.t, self.scratch)
        self.pending = True

    def sparse_scores(self) -> tuple[np.ndarray, np.ndarray]:
        if self.pending:
            self._score()
        return super().sparse_scores()

    def _score(self) -> np.ndarray:
        """The full query at the newest instance into ``cur_ids`` / ``cur_vals``; returns the squared distances."""
        metric, t = self.metric, self.t
        ids, sq = metric.within(self.chain, t, self.scratch)
        self.cur_ids, self.cur_vals = (ids, metric.scores_of(sq, t, self.scratch)) if ids.shape[0] \
            else (_EMPTY_IDS, _EMPTY_VALS)
        self.pending, self.full_count = False, ids.shape[0]
        return sq

    def top_k(self, k: int, pool: str) -> Neighbourhood | None:
        """``TopKSelector(k, pool).select(chain, *self.sparse_scores())``, from the candidates within ``r'`` when they decide it."""
        if not self.pending:
            return None  # scored already (or include_current=False): the agent selects from sparse_scores
        chain, metric, scratch, t = self.chain, self.metric, self.scratch, self.t
        reach = float(metric.cutoff) * metric.width(t, scratch.emb.dim)
        asked = k if pool == "global" else k * chain.n_actions
        if self.near_sq is not None and self.full_count > self.TRY_ABOVE * asked and scratch.emb.settled:
            near = math.sqrt(min(self.near_sq, 0.64 * reach * reach))  # at most 0.8 of the reach: else the full query
            ids, sq = metric.within(chain, t, scratch, near)
            vals = metric.scores_of(sq, t, scratch)
            beyond = metric.scores_of(np.array([near * near]), t, scratch)[0]  # the most a farther candidate scores
            strong = vals > beyond * (1.0 + 1e-9)
            if pool == "global":  # (more than k: the selection sorts them then, as it does the full set)
                decided = int(strong.sum()) >= k and ids.shape[0] > k
            else:
                nxt = chain.next_actions(ids[strong])
                decided = bool((np.bincount(nxt[nxt >= 0], minlength=chain.n_actions) >= k).all())
            if decided:
                return self._aim(select_top_k(chain, ids - chain.start, vals, k, pool), ids, sq, k)
        sq = self._score()
        return self._aim(select_top_k(chain, self.cur_ids - chain.start, self.cur_vals, k, pool), self.cur_ids, sq, k)

    def _aim(self, nb: Neighbourhood, ids: np.ndarray, sq: np.ndarray, k: int) -> Neighbourhood:
        """``nb``, after setting the next ``r'`` from its farthest neighbour (the full reach unless every pool is full)."""
        if nb.pooled:
            chosen = nb.members(0)[0]
            full = chosen.shape[0] == k
        else:
            chosen, _, bounds = nb.flat()
            full = all(hi - lo == k for lo, hi in zip(bounds, bounds[1:]))
        # a pool short of k within the whole reach: the next instance, close by, likely has one too (no try)
        self.near_sq = 2.25 * float(sq[np.searchsorted(ids, chosen)].max()) if full and chosen.shape[0] else None
        return nb


WindowRBFMetric.state_type = WindowRBFState

__all__ = ["WindowRBFMetric", "WindowRBFState", "WindowScratch"]
