"""The shipped rooms meet the criteria the paper experiment needs; the planner is exact.

The paper room must let the experiment test partial observability, not
exploration: the gamma-optimal policy (through the real env and the paper's
reflex arbiter) reaches the lamp from every start within the evaluation's
100 steps, obstacles matter (a start's straight line to the lamp is
blocked), the starts are far (>= 600 mm) and light reaches every start's
region.  The shadow room is kept as the hard case: a start's region has no
light at all.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ibrl.core.arbiter import Arbiter
from ibrl.core.errors import ConfigError
from ibrl.envs.khepera import ROOMS, KheperaLightEnv, ReflexAvoidance, RoomLayout, paper_layout, shadow_layout
from ibrl.envs.khepera.planning import PoseGraph, build_pose_graph, greedy_path, plan, value_iteration
from ibrl.envs.khepera.plot import reward_map

PAPER_PENALTY = -0.25  # experiment=khepera_paper's arbiter.reflex_penalty
GAMMA = 0.9
REACH_MM = 150.0
EVAL_STEPS = 100


@pytest.fixture(scope="module")
def paper_plan():
    env = KheperaLightEnv(room="paper")
    return plan(env, Arbiter([ReflexAvoidance()], reflex_penalty=PAPER_PENALTY), GAMMA, EVAL_STEPS)


def region_lit(layout: RoomLayout, region: int) -> float:
    """The best reward at any pose (20 mm grid, four headings) of ``region``."""
    rewards = reward_map(layout, cell=20.0)
    best = 0.0
    for j, i in zip(*np.nonzero(np.isfinite(rewards))):
        if layout.region_of((i + 0.5) * 20.0, (j + 0.5) * 20.0) == region:
            best = max(best, float(rewards[j, i]))
    return best


# ------------------------------------------------------------------------------------ the paper room
def test_paper_room_is_the_default():
    assert KheperaLightEnv().layout == paper_layout() == RoomLayout.named("paper")
    assert set(ROOMS) >= {"paper", "shadow"}


@pytest.mark.slow
def test_paper_room_optimal_policy_reaches_the_lamp_from_every_start(paper_plan):
    graph, _, paths = paper_plan
    for k, path in enumerate(paths):
        reach = path.steps_to_within(REACH_MM)
        assert reach is not None and reach <= EVAL_STEPS, f"start {k}: the optimum never comes within {REACH_MM} mm"
        assert path.final_distance <= REACH_MM, f"start {k}: the optimum ends {path.final_distance:.0f} mm away"
        assert not any(path.overridden), f"start {k}: the optimum summons the reflex"


def test_paper_room_obstacles_matter_and_starts_are_far():
    layout = paper_layout()
    blocked = [k for k, (x, y, _) in enumerate(layout.starts) if layout.boxes_on_segment((x, y), layout.light)]
    assert blocked, "no start's straight line to the lamp crosses a box: the obstacles would not matter"
    for k, (x, y, _) in enumerate(layout.starts):
        assert math.dist((x, y), layout.light) >= 600.0, f"start {k} is nearer than 600 mm to the lamp"


@pytest.mark.slow
def test_paper_room_light_reaches_every_start_region():
    layout = paper_layout()
    for k, (x, y, _) in enumerate(layout.starts):
        assert region_lit(layout, layout.region_of(x, y)) > 0.0, f"start {k}'s region gets no light at all"


@pytest.mark.slow
def test_shadow_room_is_the_exploration_bound_case():
    layout = shadow_layout()
    x, y, _ = layout.starts[1]
    assert region_lit(layout, layout.region_of(x, y)) == 0.0  # start 1's whole region is dark
    assert all(layout.boxes_on_segment((x, y), layout.light) for x, y, _ in layout.starts)


def test_rooms_by_name_and_overrides():
    env = KheperaLightEnv(room="shadow", layout={"light": (850.0, 450.0)})
    assert env.layout.boxes == shadow_layout().boxes and env.layout.light == (850.0, 450.0)
    with pytest.raises(ConfigError, match=r"unknown room 'attic'.*\['paper', 'shadow'\]"):
        KheperaLightEnv(room="attic")
    with pytest.raises(ConfigError, match=r"unknown layout field\(s\) \['lamp'\]"):
        RoomLayout.from_config({"lamp": (1, 2)})


@given(st.floats(0, 1000), st.floats(0, 600), st.floats(0, 1000), st.floats(0, 600))
@settings(max_examples=200, deadline=None)
def test_boxes_on_segment_matches_dense_sampling(ax, ay, bx, by):
    layout = paper_layout()
    ts = np.linspace(0.0, 1.0, 2001)
    xs, ys = ax + ts * (bx - ax), ay + ts * (by - ay)
    exact = layout.boxes_on_segment((ax, ay), (bx, by))
    for i, (x0, y0, x1, y1) in enumerate(layout.boxes):
        sampled = bool(np.any((xs >= x0) & (xs <= x1) & (ys >= y0) & (ys <= y1)))
        if sampled:  # sampling can miss a corner graze, never invent a hit
            assert i in exact


# ------------------------------------------------------------------------------------ the planner
def test_value_iteration_equals_brute_force_on_a_small_graph():
    rng = np.random.default_rng(100)
    n, a = 6, 3
    graph = PoseGraph(poses=[(float(i), 0.0, 0) for i in range(n)], successor=rng.integers(n, size=(n, a)),
                      reward=rng.uniform(-1, 1, size=(n, a)), env_reward=np.zeros((n, a)),
                      overridden=np.zeros((n, a), dtype=bool), distance=np.arange(n, dtype=float), start_index=[0])
    gamma = 0.8
    q = value_iteration(graph, gamma)
    # brute force: the best of all deterministic stationary policies, each evaluated exactly
    best = np.full(n, -np.inf)
    for code in range(a ** n):
        policy = [(code // a ** i) % a for i in range(n)]
        p_matrix = np.zeros((n, n))
        r = np.empty(n)
        for s, act in enumerate(policy):
            p_matrix[s, graph.successor[s, act]] = 1.0
            r[s] = graph.reward[s, act]
        best = np.maximum(best, np.linalg.solve(np.eye(n) - gamma * p_matrix, r))
    np.testing.assert_allclose(q.max(axis=1), best, atol=1e-8)
    path = greedy_path(graph, q, 0, steps=5)
    assert len(path.poses) == 6 and path.actions[0] == int(np.argmax(q[0]))


def test_pose_graph_replays_the_real_env():
    env = KheperaLightEnv(room="paper")
    arbiter = Arbiter([ReflexAvoidance()], reflex_penalty=PAPER_PENALTY)
    graph = build_pose_graph(env, arbiter, starts=[(100.0, 500.0, 0)], max_poses=50_000)
    rng = np.random.default_rng(101)
    for p in rng.choice(len(graph.poses), size=25, replace=False):
        for a in range(3):
            obs, info = env.reset(options={"start": graph.poses[p]})
            decision = arbiter.decide(obs, info, a)
            _, reward, _, _, info = env.step(decision.action)
            x, y, o = graph.poses[graph.successor[p, a]]
            assert math.isclose(info["position"][0], x, abs_tol=0.01) and math.isclose(info["position"][1], y, abs_tol=0.01)
            assert info["orientation"] == o and graph.env_reward[p, a] == reward
            assert graph.reward[p, a] == (PAPER_PENALTY if decision.overridden else reward)


def test_planner_refuses_a_noisy_env():
    with pytest.raises(ConfigError, match="noise-free"):
        build_pose_graph(KheperaLightEnv(sensor_noise=0.05))


@pytest.mark.slow
def test_ibrl_plan_command_writes_the_plan(tmp_path, capsys):
    from ibrl.experiment.plan import main

    assert main(["--out", str(tmp_path), "--no-plot", "env.layout.starts=[[100,500,0]]"]) == 0
    printed = capsys.readouterr().out
    assert "starts reached (<= 150 mm at the end): 1 of 1" in printed
    plan_json = json.loads((tmp_path / "plan.json").read_text())
    assert plan_json["starts_reached"] == 1 and plan_json["final_distance_mm_0"] <= REACH_MM
    assert len(plan_json["paths"][0]["actions"]) == EVAL_STEPS
    assert main(["--out", str(tmp_path), "env=tiger"]) == 1  # not a Khepera room: one clear line, exit 1
    assert "has no layout" in capsys.readouterr().err


def test_dance_turns_split_at_the_end_and_on_the_way():
    from ibrl.core.evaluation import EvalEpisode
    from ibrl.envs.khepera import TURN_LEFT as L, TURN_RIGHT as R, FORWARD as F
    from ibrl.envs.khepera.figures import KheperaFigures

    # dance at (0, 0), walk forward to (27.5, 0), dance again there until the end
    actions = [L, R, L, R, F, R, L, R]
    xs = [0.0] * 5 + [27.5] * 4  # the position after each action (infos[0] is the reset)
    ep = EvalEpisode(actions=actions, rewards=[0.0] * len(actions),
                     infos=[{"position": (x, 0.0), "distance_to_light": 100.0, "collision": False} for x in xs],
                     layers=["learner"] * len(actions))
    fig = KheperaFigures().figures(None, [ep])
    assert fig["dance_turns"] == 3  # LRL, RLR at the start; RLR at the end
    assert fig["dance_turns_at_end"] == 1 and fig["dance_turns_on_way"] == 2
