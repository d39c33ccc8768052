"""Reflex obstacle avoidance and hand-coded phototaxis."""

from __future__ import annotations


import numpy as np
import pytest

from ibrl.envs.khepera.behaviours import Phototaxis, ReflexAvoidance
from ibrl.core.errors import ConfigError
from ibrl.core.protocols import Behaviour
from ibrl.envs.khepera import ROBOT_RADIUS, KheperaLightEnv, RoomLayout, default_layout
from ibrl.envs.khepera.planning import sweep_clearance
from ibrl.envs.khepera.sensors import SensorArray

DARK = 500.0


def prox(**readings):
    p = np.zeros(8)
    for k, v in readings.items():
        p[int(k[1:])] = v
    return {"proximity": p}


def light(default=DARK, **readings):
    v = np.full(8, default)
    for k, val in readings.items():
        v[int(k[1:])] = val
    return {"light": v}


def random_layouts(n, seed):
    rng = np.random.default_rng(seed)
    out = [default_layout()]
    while len(out) < n:
        boxes = []
        for _ in range(6):
            w, h = rng.uniform(20, 200, size=2)
            x0, y0 = rng.uniform(0, 1000 - w), rng.uniform(0, 600 - h)
            boxes.append((x0, y0, x0 + w, y0 + h))
        try:
            out.append(RoomLayout(boxes=tuple(boxes), light=(999.0, 599.0), starts=((500.0, 300.0, 0),)))
        except ConfigError:
            continue
    return out


def arbitrated_run(env, reflex, steps, seed):
    """Random actions, with the reflex taking over whenever it fires (subsumption)."""
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed)
    collisions = activations = 0
    for _ in range(steps):
        action = int(rng.integers(3))
        override = reflex.propose(obs, info)
        if override is not None:
            action, activations = override, activations + 1
        obs, _, _, _, info = env.step(action)
        collisions += info["collision"]
    return collisions, activations


# --------------------------------------------------------------- protocol
def test_behaviours_follow_the_protocol_and_store_their_params():
    reflex = ReflexAvoidance(threshold=200.0, front_sensors=(2, 3), name="r")
    photo = Phototaxis(name="p", tolerance=5.0)
    assert isinstance(reflex, Behaviour) and isinstance(photo, Behaviour)
    assert reflex.name == "r" and reflex.threshold == 200.0 and reflex.front_sensors == (2, 3)
    assert reflex.get_params()["threshold"] == 200.0
    assert photo.get_params() == {**Phototaxis().get_params(), "name": "p", "tolerance": 5.0}
    assert "ReflexAvoidance(threshold=200.0" in repr(reflex)


# ----------------------------------------------------------------- reflex
def test_reflex_abstains_without_proximity_or_in_the_open():
    reflex = ReflexAvoidance()
    assert reflex.propose(None, {}) is None
    assert reflex.propose(None, {"light": np.zeros(8)}) is None
    assert reflex.propose(None, prox()) is None
    assert reflex.propose(None, prox(p2=59.0, p3=59.0, p1=449.0, p4=449.0, p0=899.0, p5=899.0)) is None


def test_reflex_turns_away_from_the_more_obstructed_side():
    reflex = ReflexAvoidance()
    assert reflex.propose(None, prox(p2=300.0, p1=100.0)) == 1  # obstacle ahead-left: turn right
    assert reflex.propose(None, prox(p3=300.0, p4=100.0)) == 2  # ahead-right: turn left
    assert reflex.propose(None, prox(p4=600.0)) == 2
    assert reflex.propose(None, prox(p0=950.0)) == 1  # scraping a wall on the left
    assert reflex.propose(None, prox(p2=300.0, p3=300.0)) == 2  # a tie turns left
    custom = ReflexAvoidance(threshold=100.0, front_sensors=(2,), right_action=7, left_action=8)
    assert custom.propose(None, prox(p2=100.0)) == 7 and custom.propose(None, prox(p1=1000.0)) is None


def test_reflex_rejects_inconsistent_thresholds():
    with pytest.raises(ConfigError, match="threshold"):
        ReflexAvoidance(threshold=(1.0, 2.0), front_sensors=(1, 2, 3))
    with pytest.raises(ConfigError, match="proximity"):
        ReflexAvoidance().propose(None, {"proximity": [0.0] * 4})


def test_reflex_lets_forward_through_only_when_the_sweep_is_clear():
    """Wherever the reflex abstains next to obstacles, a forward step (even 20% long) touches nothing."""
    reflex = ReflexAvoidance()
    rng = np.random.default_rng(0)
    fired = 0
    for layout in random_layouts(8, seed=1):
        sensors = SensorArray(layout)
        checked = 0
        while checked < 1500:
            x, y = rng.uniform(28.0, layout.width - 28.0), rng.uniform(28.0, layout.height - 28.0)
            if not ROBOT_RADIUS < layout.clearance(x, y) < ROBOT_RADIUS + 60.0:
                continue  # only poses near something are interesting
            o = int(rng.integers(4))
            checked += 1
            if reflex.propose(None, {"proximity": sensors.proximity(x, y, o)}) is None:
                assert sweep_clearance(layout, x, y, o, length=1.2 * 27.5) >= ROBOT_RADIUS, (layout, x, y, o)
            else:
                fired += 1
    assert fired > 100


@pytest.mark.parametrize("noise", [0.0, 0.05])
def test_reflex_arbitration_means_zero_collisions(noise):
    reflex = ReflexAvoidance()
    total_activations = 0
    for seed in range(3):
        env = KheperaLightEnv(sensor_noise=noise, motor_noise=noise, max_episode_steps=10**6)
        collisions, activations = arbitrated_run(env, reflex, 5000, seed)
        assert collisions == 0
        total_activations += activations
    assert total_activations > 500  # the reflex did the work: without it, the same runs collide
    env = KheperaLightEnv(sensor_noise=noise, motor_noise=noise, max_episode_steps=10**6)
    assert arbitrated_run(env, ReflexAvoidance(threshold=2000.0, side_threshold=None), 5000, 0)[0] > 0


# ------------------------------------------------------------- phototaxis
def test_phototaxis_rules():
    photo = Phototaxis(max_turns=None)
    assert photo.propose(None, {}) is None
    assert photo.propose(None, light()) == 0  # nothing seen: wander forward
    assert photo.propose(None, light(p2=100.0, p3=110.0, p1=200.0)) == 0  # front brightest
    assert photo.propose(None, light(p1=100.0, p2=200.0)) == 2  # brighter on the left
    assert photo.propose(None, light(p7=300.0)) == 2  # behind on the left
    assert photo.propose(None, light(p5=100.0, p3=300.0)) == 1  # brighter on the right
    assert photo.propose(None, light(p6=300.0)) == 1


def test_phototaxis_breaks_dithering_after_max_turns():
    photo = Phototaxis(max_turns=3)
    seen = [photo.propose(None, light(p1=100.0)) for _ in range(8)]
    assert seen == [2, 2, 2, 0, 2, 2, 2, 0]


def run_phototaxis(env, start, steps):
    reflex, photo = ReflexAvoidance(), Phototaxis()
    obs, info = env.reset(options={"start": start})
    closest, collisions = info["distance_to_light"], 0
    for _ in range(steps):
        action = reflex.propose(obs, info)
        action = photo.propose(obs, info) if action is None else action
        obs, _, _, _, info = env.step(action)
        closest = min(closest, info["distance_to_light"])
        collisions += info["collision"]
    return closest, collisions


def test_phototaxis_with_reflex_finds_the_lamp_in_an_open_room():
    env = KheperaLightEnv(layout=RoomLayout(light=(850.0, 450.0), starts=((100.0, 100.0, 0),)))
    for start in [(100.0, 100.0, 0), (100.0, 500.0, 2), (900.0, 80.0, 3), (500.0, 300.0, 1)]:
        closest, collisions = run_phototaxis(env, start, 150)
        assert closest < 60.0 and collisions == 0


def test_phototaxis_with_reflex_is_collision_free_in_the_default_room():
    # Among boxes that shade the lamp a pure light follower can loop far from it (a
    # baseline, not a solution); with the reflex above it, it never hits anything.
    env = KheperaLightEnv()
    results = [run_phototaxis(env, start, 300) for start in env.evaluation_starts]
    assert all(collisions == 0 for _, collisions in results)
    assert min(closest for closest, _ in results) < 100.0
