"""Oracle references for a room: shortest action sequences and the gamma-optimal policy (noise-free).

:func:`shortest_actions` is a breadth-first search over the poses a robot
can reach from a start with the env's three actions (positions on the
start's 27.5 mm lattice, four orientations), with a geometric test for a
forward step: the swept disc keeps at least ``margin`` mm from every wall and
box (exact for axis-aligned sweeps and boxes).

:func:`plan` is the gamma-optimal reference the results report beside the
learners (``ibrl-plan``): :func:`build_pose_graph` steps the *real* env from
every reachable pose, through the run's arbiter, so the reward each action
earns is the learner's own (the reflex penalty included);
:func:`value_iteration` solves the optimal action values on that
deterministic graph; :func:`greedy_path` follows them from each start.
Both know the robot's pose: they are oracles, not learners.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from ibrl.core.errors import ConfigError
from ibrl.envs.khepera.layout import FORWARD_STEP, ORIENTATION_VECTORS, RoomLayout


def sweep_clearance(layout: RoomLayout, x: float, y: float, orientation: int, length: float = FORWARD_STEP) -> float:
    """Distance from the segment swept by the centre in one forward step to the nearest surface."""
    ux, uy = ORIENTATION_VECTORS[orientation]
    x2, y2 = x + ux * length, y + uy * length
    xa, xb = min(x, x2), max(x, x2)
    ya, yb = min(y, y2), max(y, y2)
    d = min(xa, ya, layout.width - xb, layout.height - yb)
    for x0, y0, x1, y1 in layout.boxes:
        dx = max(x0 - xb, 0.0, xa - x1)
        dy = max(y0 - yb, 0.0, ya - y1)
        d = min(d, math.hypot(dx, dy))
    return d


def shortest_actions(
    layout: RoomLayout,
    start: tuple[float, float, int],
    goal_distance: float = 100.0,
    margin: float = 1.0,
    max_actions: int = 1000,
) -> list[int] | None:
    """The shortest action list (0 forward, 1 right, 2 left) that brings the
    robot's centre within ``goal_distance`` mm of the lamp, or ``None``."""
    x0, y0, o0 = float(start[0]), float(start[1]), int(start[2])
    lx, ly = layout.light
    need = layout.robot_radius + margin
    parent: dict[tuple[int, int, int], tuple[tuple[int, int, int], int] | None] = {(0, 0, o0): None}
    queue = deque([((0, 0, o0), 0)])
    while queue:
        state, depth = queue.popleft()
        i, j, o = state
        x, y = x0 + i * FORWARD_STEP, y0 + j * FORWARD_STEP
        if math.hypot(x - lx, y - ly) <= goal_distance:
            actions = []
            while parent[state] is not None:
                state, a = parent[state]
                actions.append(a)
            return actions[::-1]
        if depth >= max_actions:
            continue
        ux, uy = ORIENTATION_VECTORS[o]
        moves = [((i + int(ux), j + int(uy), o), 0)] if sweep_clearance(layout, x, y, o) >= need else []
        moves += [((i, j, (o - 1) % 4), 1), ((i, j, (o + 1) % 4), 2)]
        for nxt, a in moves:
            if nxt not in parent:
                parent[nxt] = (state, a)
                queue.append((nxt, depth + 1))
    return None


# ------------------------------------------------------------------------------------------
# The gamma-optimal policy through the real env and arbiter (an oracle reference, not a learner)
# ------------------------------------------------------------------------------------------
@dataclass
class PoseGraph:
    """Every pose a noise-free robot reaches from some starts, with each action's outcome.

    Built by :func:`build_pose_graph` by stepping the real env from every
    pose, with the arbiter between the proposal and the env exactly as in a
    training step.  ``poses[p]`` is ``(x, y, orientation)``; for pose ``p``
    and *proposed* action ``a``: ``successor[p, a]`` the pose reached,
    ``reward[p, a]`` the learner's reward (the reflex penalty when a layer
    overrode the proposal, else the env's reward), ``overridden[p, a]``
    whether a layer above the learner acted and ``env_reward[p, a]`` the
    env's own reward.  ``distance[p]`` is the distance (mm) from the pose to
    the lamp; ``start_index[k]`` the pose of start ``k``.
    """

    poses: list[tuple[float, float, int]]
    successor: np.ndarray  # int64 (P, A)
    reward: np.ndarray  # float64 (P, A)
    env_reward: np.ndarray  # float64 (P, A)
    overridden: np.ndarray  # bool (P, A)
    distance: np.ndarray  # float64 (P,)
    start_index: list[int]


def _pose_key(x: float, y: float, o: int) -> tuple[int, int, int]:
    # 0.01 mm: the noise-free physics is exact to far better than this on the lattice
    return (int(round(x * 100.0)), int(round(y * 100.0)), int(o))


def build_pose_graph(env: Any, arbiter: Any = None, starts: Sequence[tuple[float, float, int]] | None = None,
                     max_poses: int = 200_000) -> PoseGraph:
    """Explore every pose reachable from ``starts`` by stepping ``env`` (a noise-free Khepera env).

    ``env`` is a :class:`~ibrl.envs.khepera.env.KheperaLightEnv` (or a
    wrapper of one) with ``sensor_noise = motor_noise = 0``; ``arbiter`` an
    :class:`~ibrl.core.arbiter.Arbiter` (``None``: the learner always acts),
    whose ``learner_reward`` gives the learner's reward (its reflex penalty
    on a step a layer took over).  ``starts`` default to the
    layout's evaluation starts.  Each (pose, action) pair costs one
    ``reset`` and one ``step``.

    Raises
    ------
    ConfigError
        If the env has noise (the graph would not be a fixed function), or
        more than ``max_poses`` poses are reachable.
    """
    base = env.unwrapped
    if getattr(base, "sensor_noise", 0.0) or getattr(base, "motor_noise", 0.0):
        raise ConfigError("the planner needs a noise-free env: set sensor_noise=0 and motor_noise=0")
    starts = list(base.layout.starts if starts is None else starts)
    n_actions = int(env.action_space.n)
    index: dict[tuple[int, int, int], int] = {}
    poses: list[tuple[float, float, int]] = []

    def add(pose: tuple[float, float, int]) -> int:
        key = _pose_key(*pose)
        p = index.get(key)
        if p is None:
            p = index[key] = len(poses)
            poses.append(pose)
            if len(poses) > max_poses:
                raise ConfigError(f"more than {max_poses} reachable poses: is the env noise-free?")
        return p

    start_index = [add((float(x), float(y), int(o))) for x, y, o in starts]
    successor, reward, env_reward, overridden = [], [], [], []
    p = 0
    while p < len(poses):
        pose = poses[p]
        row_s, row_r, row_e, row_o = [], [], [], []
        for a in range(n_actions):
            obs, info = env.reset(options={"start": pose})
            decision = arbiter.decide(obs, info, a) if arbiter is not None else None
            executed = decision.action if decision is not None else a
            was_overridden = bool(decision is not None and decision.overridden)
            obs, r, _, _, info = env.step(executed)
            (x, y), o = info["position"], int(info["orientation"])
            row_s.append(add((float(x), float(y), o)))
            row_e.append(float(r))
            row_r.append(float(arbiter.learner_reward(decision, float(r))) if decision is not None else float(r))
            row_o.append(was_overridden)
        successor.append(row_s)
        reward.append(row_r)
        env_reward.append(row_e)
        overridden.append(row_o)
        p += 1
    lx, ly = base.layout.light
    distance = np.array([math.hypot(x - lx, y - ly) for x, y, _ in poses])
    return PoseGraph(poses, np.array(successor, dtype=np.int64), np.array(reward), np.array(env_reward),
                     np.array(overridden, dtype=bool), distance, start_index)


def value_iteration(graph: PoseGraph, gamma: float = 0.9, tol: float = 1e-10, max_sweeps: int = 100_000) -> np.ndarray:
    """Optimal action values ``Q[p, a] = reward[p, a] + gamma * max_b Q[successor[p, a], b]``.

    Deterministic transitions, no terminal states (the env never
    terminates); iterates to a sup-norm change below ``tol``.  float64 ``(P, A)``.
    """
    if not 0.0 <= gamma < 1.0:
        raise ConfigError(f"value iteration needs 0 <= gamma < 1, got {gamma}")
    q = np.zeros_like(graph.reward)
    for _ in range(max_sweeps):
        new = graph.reward + gamma * q.max(axis=1)[graph.successor]
        change = float(np.abs(new - q).max()) if q.size else 0.0
        q = new
        if change < tol:
            break
    return q


@dataclass
class PlannedPath:
    """A greedy path of the optimal policy: poses (steps + 1 of them), actions, per-step figures."""

    poses: list[tuple[float, float, int]]
    actions: list[int]
    rewards: list[float]  # env rewards of each step
    overridden: list[bool]
    distances: list[float]  # distance to the lamp at each pose, the start included

    @property
    def final_distance(self) -> float:
        return self.distances[-1]

    @property
    def min_distance(self) -> float:
        return min(self.distances)

    @property
    def dark_steps(self) -> int:
        """Steps whose env reward was 0: no light reached the front sensors."""
        return sum(1 for r in self.rewards if r <= 0.0)

    def steps_to_within(self, radius: float) -> int | None:
        """The first step at which the robot is within ``radius`` mm of the lamp (``None``: never)."""
        return next((k for k, d in enumerate(self.distances) if d <= radius), None)


def greedy_path(graph: PoseGraph, q: np.ndarray, start: int, steps: int = 100) -> PlannedPath:
    """Follow ``argmax_a q`` (ties: the lowest action) for ``steps`` steps from pose index ``start``."""
    p = start
    path = PlannedPath([graph.poses[p]], [], [], [], [float(graph.distance[p])])
    for _ in range(steps):
        a = int(np.argmax(q[p]))
        path.actions.append(a)
        path.rewards.append(float(graph.env_reward[p, a]))
        path.overridden.append(bool(graph.overridden[p, a]))
        p = int(graph.successor[p, a])
        path.poses.append(graph.poses[p])
        path.distances.append(float(graph.distance[p]))
    return path


def plan(env: Any, arbiter: Any = None, gamma: float = 0.9,
         steps: int = 100) -> tuple[PoseGraph, np.ndarray, list[PlannedPath]]:
    """The pose graph, its optimal ``Q`` and the greedy optimal path from every evaluation start."""
    graph = build_pose_graph(env, arbiter)
    q = value_iteration(graph, gamma)
    return graph, q, [greedy_path(graph, q, s, steps) for s in graph.start_index]
