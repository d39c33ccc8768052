"""The Khepera light room: contract, physics, sensors, layouts, rendering."""

from __future__ import annotations

import math
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import ibrl  # noqa: F401  (registers ibrl/KheperaLight-v0)
from ibrl.core.encoders import global_features_of, make_encoder
from ibrl.core.errors import ConfigError
from ibrl.envs.khepera import (
    BRIGHT,
    DARK,
    FORWARD_STEP,
    ROBOT_RADIUS,
    KheperaLightEnv,
    RoomLayout,
    default_layout,
    shadow_layout,
    plot_paths,
)
from ibrl.envs.khepera.physics import COLLISION_SLOP
from ibrl.envs.khepera.planning import shortest_actions, sweep_clearance
from ibrl.envs.khepera.sensors import SensorArray, proximity_distance, proximity_response

OPEN_ROOM = dict(width=1000.0, height=600.0, boxes=(), light=(900.0, 300.0), starts=((100.0, 300.0, 0),))


def random_steps(env, n, seed, start=None):
    """Run n random actions; return positions, observations and rewards."""
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed, options={"start": start} if start is not None else None)
    positions, observations, rewards, collisions = [info["position"]], [obs], [], []
    for _ in range(n):
        obs, reward, terminated, truncated, info = env.step(int(rng.integers(3)))
        positions.append(info["position"])
        observations.append(obs)
        rewards.append(reward)
        collisions.append(info["collision"])
    return np.array(positions), np.array(observations), np.array(rewards), np.array(collisions)


# ------------------------------------------------------------------ contract
@pytest.mark.parametrize("obs_mode", ["discrete", "continuous"])
def test_check_env_passes_without_warnings(obs_mode):
    env = gymnasium.make("ibrl/KheperaLight-v0", obs_mode=obs_mode, render_mode="rgb_array")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    assert [str(w.message) for w in caught] == []


def test_gymnasium_make_after_import_ibrl():
    env = gymnasium.make("ibrl/KheperaLight-v0")
    assert isinstance(env.unwrapped, KheperaLightEnv)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert env.unwrapped.layout == default_layout()
    assert env.unwrapped.evaluation_starts == default_layout().starts
    assert len(env.unwrapped.evaluation_starts) == 3


def test_observation_space_size_and_global_features():
    env = KheperaLightEnv(room="shadow")
    assert tuple(env.observation_space.nvec) == (6, 4, 4, 4, 4, 4, 4, 4, 4, 4)
    assert int(np.prod(env.observation_space.nvec)) == 1_572_864
    assert global_features_of(env.observation_space) == (0, 1)
    assert make_encoder(env.observation_space).global_features == (0, 1)
    cont = KheperaLightEnv(room="shadow", obs_mode="continuous")
    assert cont.observation_space.shape == (18,)
    assert global_features_of(cont.observation_space) == (16, 17)


def test_info_keys_and_consistency_with_observation():
    env = KheperaLightEnv(room="shadow", sensor_noise=0.05)
    obs, info = env.reset(seed=3)
    rng = np.random.default_rng(3)
    for _ in range(300):
        obs, reward, terminated, truncated, info = env.step(int(rng.integers(3)))
        assert set(info) >= {"position", "heading", "orientation", "distance_to_light", "collision", "proximity", "light", "region"}
        x, y = info["position"]
        assert info["region"] == env.layout.region_of(x, y) == obs[0]
        assert info["orientation"] == obs[1]
        assert info["heading"] == pytest.approx(info["orientation"] * math.pi / 2)
        assert info["distance_to_light"] == pytest.approx(math.dist((x, y), env.layout.light))
        assert isinstance(info["collision"], bool)
        prox, light = np.asarray(info["proximity"]), np.asarray(info["light"])
        assert prox.shape == light.shape == (8,)
        assert ((prox >= 0) & (prox <= 1023)).all() and ((light >= BRIGHT) & (light <= DARK)).all()
        norm = (DARK - light[1:5]) / (DARK - BRIGHT)
        assert reward == pytest.approx(norm.mean())  # the documented reward formula
        assert list(obs[2:6]) == [sum(v > c for c in env.light_cuts) for v in norm]
        assert list(obs[6:10]) == [sum(v >= c for c in env.proximity_cuts) for v in prox[1:5]]
        assert not terminated


def test_continuous_observation_holds_raw_readings_not_position():
    env = KheperaLightEnv(room="shadow", obs_mode="continuous")
    obs, info = env.reset(seed=1)
    obs, *_, info = env.step(0)
    np.testing.assert_allclose(obs[:8], info["proximity"], rtol=1e-6)
    np.testing.assert_allclose(obs[8:16], info["light"], rtol=1e-6)
    assert obs[16] == pytest.approx(info["heading"]) and obs[17] == info["region"]


def test_same_seed_same_trajectory_with_noise():
    make = lambda: KheperaLightEnv(room="shadow", sensor_noise=0.05, motor_noise=0.05)  # noqa: E731
    a = random_steps(make(), 300, seed=11)
    b = random_steps(make(), 300, seed=11)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    c = random_steps(make(), 300, seed=12)
    assert not np.array_equal(a[0], c[0])
    # Re-seeding the same instance replays the episode too.
    env = make()
    random_steps(env, 50, seed=5)
    d = random_steps(env, 300, seed=11)
    np.testing.assert_array_equal(a[0], d[0])
    np.testing.assert_array_equal(a[2], d[2])


def test_truncation_and_no_termination():
    env = KheperaLightEnv(room="shadow", max_episode_steps=5)
    env.reset(seed=0)
    flags = [env.step(1)[2:4] for _ in range(5)]
    assert flags == [(False, False)] * 4 + [(False, True)]


def test_actions_turn_and_move():
    env = KheperaLightEnv(layout=OPEN_ROOM)
    obs, info = env.reset(options={"start": (500.0, 300.0, 0)})
    _, _, _, _, info = env.step(2)  # left: east -> north, no motion
    assert info["orientation"] == 1 and info["position"] == (500.0, 300.0)
    _, _, _, _, info = env.step(0)
    assert info["position"] == pytest.approx((500.0, 300.0 + FORWARD_STEP))
    _, _, _, _, info = env.step(1)  # right: north -> east
    _, _, _, _, info = env.step(1)  # right: east -> south
    assert info["orientation"] == 3


def test_invalid_action_raises_clear_error():
    env = KheperaLightEnv(room="shadow")
    env.reset(seed=0)
    for bad in (3, -1, 1.5, "0", None):
        with pytest.raises(ValueError, match=r"Discrete\(3\)"):
            env.step(bad)
    env.step(np.int64(2))  # numpy integers are fine


def test_step_before_reset_raises():
    with pytest.raises(RuntimeError, match="reset"):
        KheperaLightEnv(room="shadow").step(0)


# ---------------------------------------------------------------- starts
def test_reset_start_options():
    env = KheperaLightEnv(room="shadow")
    _, info = env.reset(options={"start": (400.0, 300.0, math.pi)})  # radians snap to the compass
    assert info["position"] == (400.0, 300.0) and info["orientation"] == 2
    _, info = env.reset(options={"start": (400.0, 300.0, 3)})  # an int is a compass index
    assert info["orientation"] == 3
    _, info = env.reset(options={"start": 1})  # an evaluation start by index
    assert (*info["position"], info["orientation"]) == env.evaluation_starts[1]


@pytest.mark.parametrize(
    "start, message",
    [
        ((10.0, 300.0, 0), "not inside the room"),
        ((1200.0, 300.0, 0), "not inside the room"),
        ((290.0, 300.0, 0), "overlaps obstacle"),
        ((300.0, 140.0, 0), "overlaps obstacle"),  # the disc's edge, not its centre, touches the box
        ((400.0, 300.0, 7), "heading"),
        (9, "out of range"),
        ("here", "start must be"),
    ],
)
def test_bad_start_raises(start, message):
    with pytest.raises(ConfigError, match=message):
        KheperaLightEnv(room="shadow").reset(options={"start": start})


def test_random_resets_are_collision_free():
    env = KheperaLightEnv(room="shadow")
    for seed in range(200):
        _, info = env.reset(seed=seed)
        assert env.layout.clearance(*info["position"]) >= ROBOT_RADIUS


# ----------------------------------------------------------------- layouts
@pytest.mark.parametrize(
    "changes, message",
    [
        (dict(width=0.0), "empty or degenerate"),
        (dict(height=40.0), "empty or degenerate"),
        (dict(light=(880.0, 700.0)), "light .* outside the room"),
        (dict(light=(760.0, 290.0)), r"light .* inside obstacle boxes\[3\]"),
        (dict(starts=((290.0, 300.0, 0),)), r"starts\[0\].*overlaps obstacle boxes\[0\]"),
        (dict(starts=((10.0, 300.0, 0),)), r"starts\[0\].*not inside the room"),
        (dict(starts=((100.0, 300.0, 5),)), "orientation"),
        (dict(starts=()), "starts is empty"),
        (dict(boxes=((10.0, 10.0, 5.0, 50.0),)), "degenerate"),
        (dict(boxes=((900.0, 10.0, 1100.0, 50.0),)), "outside the room"),
        (dict(region_x_splits=(600.0, 300.0)), "region_x_splits"),
        (dict(light=("a", 3)), "must be a number"),
    ],
)
def test_bad_layout_raises_config_error(changes, message):
    fields = dict(shadow_layout().__dict__)
    fields.update(changes)
    with pytest.raises(ConfigError, match=message):
        RoomLayout(**fields)
    assert issubclass(ConfigError, ValueError)


def test_layout_from_config_mapping_with_lists():
    cfg = {"width": 800, "height": 500, "boxes": [[100, 100, 200, 200]], "light": [700, 400], "starts": [[50, 50, 0]]}
    env = KheperaLightEnv(layout=cfg)
    assert env.layout.boxes == ((100.0, 100.0, 200.0, 200.0),) and env.layout.starts == ((50.0, 50.0, 0),)
    assert env.layout.region_of(799.0, 499.0) == 5 and env.layout.region_of(1.0, 1.0) == 0


def test_default_starts_reach_the_lamp_in_well_under_100_actions():
    layout = shadow_layout()
    for start in layout.starts:
        plan = shortest_actions(layout, start, goal_distance=100.0)
        assert plan is not None and len(plan) < 60
        env = KheperaLightEnv(room="shadow")
        env.reset(options={"start": start})
        for a in plan:
            *_, info = env.step(a)
            assert not info["collision"]
        assert info["distance_to_light"] <= 100.0
        # The lamp is not in plain view: the direct line would cross a box.
        assert len(plan) > math.dist(start[:2], layout.light) / FORWARD_STEP


# ----------------------------------------------------------------- sensors
def test_proximity_rises_monotonically_towards_a_wall():
    env = KheperaLightEnv(layout=OPEN_ROOM)
    _, info = env.reset(options={"start": (800.0, 300.0, 0)})  # facing the east wall
    front = [info["proximity"][2]]
    while not info["collision"]:
        *_, info = env.step(0)
        front.append(info["proximity"][2])
        assert info["proximity"][2] == info["proximity"][3]  # symmetric, head on
    assert np.all(np.diff(front) >= 0)
    assert front[0] == 0.0 and front[-1] > 900.0
    assert proximity_response(0.0) == 1023.0 and proximity_response(50.0) == 0.0
    assert proximity_distance(float(proximity_response(20.0))) == pytest.approx(20.0)


def test_light_brightens_and_reward_rises_towards_the_lamp():
    env = KheperaLightEnv(layout=OPEN_ROOM)
    _, info = env.reset(options={"start": (150.0, 300.0, 0)})  # facing the lamp at (900, 300)
    readings, rewards = [info["light"][2]], []
    while info["distance_to_light"] > 150.0:
        _, reward, _, _, info = env.step(0)
        readings.append(info["light"][2])
        rewards.append(reward)
    assert np.all(np.diff(readings) < 0)  # inverted scale: lower is brighter
    assert np.all(np.diff(rewards) > 0)
    assert readings[-1] < 150.0 < 400.0 < readings[0]


def test_light_reading_grows_with_angle_off_the_lamp():
    env = KheperaLightEnv(layout=OPEN_ROOM)
    _, facing = env.reset(options={"start": (600.0, 300.0, 0)})
    _, away = env.reset(options={"start": (600.0, 300.0, 2)})
    assert facing["light"][2] < facing["light"][1] < DARK
    assert np.all(away["light"][1:5] == DARK)  # the front looks away from the lamp


def test_box_between_robot_and_lamp_darkens_the_sensors():
    shaded = dict(OPEN_ROOM, boxes=((600.0, 250.0, 650.0, 350.0),))
    seen = KheperaLightEnv(layout=OPEN_ROOM).reset(options={"start": (300.0, 300.0, 0)})[1]["light"]
    blocked = KheperaLightEnv(layout=shaded).reset(options={"start": (300.0, 300.0, 0)})[1]["light"]
    assert np.all(seen[1:5] < DARK - 50)
    assert np.all(blocked[1:5] == DARK)
    # Beside the shadow the same room is bright again.
    side = KheperaLightEnv(layout=shaded).reset(options={"start": (300.0, 500.0, 0)})[1]["light"]
    assert side[2] < DARK - 50


def test_sensor_grids_never_hide_an_obstacle_or_a_shadow():
    """The culling grids are an optimisation: compare against a brute-force reading."""
    layout = shadow_layout()
    fast = SensorArray(layout)
    brute = SensorArray(layout)
    brute._near_grid = [[(1 << 8) - 1] * brute._nx for _ in range(brute._ny)]  # every obstacle, everywhere
    brute._occ_grid = [[(1 << 4) - 1] * brute._nx for _ in range(brute._ny)]  # every box may shade
    rng = np.random.default_rng(0)
    for _ in range(3000):
        x, y = rng.uniform(28.0, 972.0), rng.uniform(28.0, 572.0)
        if layout.clearance(x, y) < ROBOT_RADIUS:
            continue
        o = int(rng.integers(4))
        np.testing.assert_allclose(fast.proximity(x, y, o), brute.proximity(x, y, o))
        np.testing.assert_allclose(fast.light_intensity(x, y, o), brute.light_intensity(x, y, o))


def _brute_ray_distances(layout, x, y, o, fan_deg=(-30.0, -15.0, 0.0, 15.0, 30.0)):
    """Each sensor's cone, ray by ray and segment by segment, in plain Python."""
    segs = np.concatenate([layout.wall_segments(), layout.box_segments()])
    out = []
    for angle in np.radians([90, 45, 10, -10, -45, -90, -170, 170]) + o * math.pi / 2:
        ox, oy = x + ROBOT_RADIUS * math.cos(angle), y + ROBOT_RADIUS * math.sin(angle)
        best = math.inf
        for f in np.radians(fan_deg):
            dx, dy = math.cos(angle + f), math.sin(angle + f)
            for a, b in segs:
                ex, ey = b - a
                den = dx * ey - dy * ex
                if abs(den) < 1e-12:
                    continue
                wx, wy = a[0] - ox, a[1] - oy
                t, u = (wx * ey - wy * ex) / den, (wx * dy - wy * dx) / den
                if t >= 0 and 0 <= u <= 1:
                    best = min(best, t)
        out.append(best)
    return np.array(out)


def test_vectorised_ray_casting_matches_brute_force():
    layout = RoomLayout(boxes=((200.0, 100.0, 260.0, 400.0), (500.0, 250.0, 530.0, 280.0)), light=(900.0, 500.0), starts=((50.0, 50.0, 0),))
    sensors = SensorArray(layout)
    rng = np.random.default_rng(7)
    compared = 0
    while compared < 300:
        x, y = rng.uniform(28.0, 972.0), rng.uniform(28.0, 572.0)
        if not ROBOT_RADIUS < layout.clearance(x, y) < ROBOT_RADIUS + 50.0:
            continue
        o = int(rng.integers(4))
        fast = sensors.ray_distances(x, y, o)
        brute = _brute_ray_distances(layout, x, y, o)
        fast = np.full(8, np.inf) if fast is None else fast
        in_range = brute < 50.0  # beyond the sensors' range the fast path may say inf
        np.testing.assert_allclose(fast[in_range], brute[in_range], atol=1e-6)
        assert np.all(fast[~in_range] >= 50.0)
        compared += 1


# ----------------------------------------------------------------- physics
def test_physics_keeps_the_disc_out_of_walls_and_boxes_and_reports_collisions():
    env = KheperaLightEnv(room="shadow", motor_noise=0.05, max_episode_steps=10**6)
    positions, _, _, collisions = random_steps(env, 6000, seed=2)
    clearance = np.array([env.layout.clearance(x, y) for x, y in positions])
    assert clearance.min() >= ROBOT_RADIUS - 2 * COLLISION_SLOP
    assert collisions.sum() > 50  # without the reflex the robot does bump into things


def test_collision_flag_agrees_with_swept_geometry():
    """Noise-free, a forward step touches something iff its straight sweep comes within a radius."""
    env = KheperaLightEnv(room="shadow", max_episode_steps=10**6)
    rng = np.random.default_rng(4)
    _, info = env.reset(seed=4)
    clear_hits = 0
    for _ in range(4000):
        a = int(rng.integers(3))
        x, y = info["position"]
        predicted = a == 0 and sweep_clearance(env.layout, x, y, info["orientation"]) < ROBOT_RADIUS
        margin = abs(sweep_clearance(env.layout, x, y, info["orientation"]) - ROBOT_RADIUS)
        *_, info = env.step(a)
        # Grazing sweeps (within 0.05 mm of touching, e.g. sliding along a wall it rests on) may go either way.
        assert info["collision"] == predicted or margin < 0.05
        clear_hits += predicted and margin >= 0.05
    assert clear_hits > 50


def test_collision_flag_matches_geometry_head_on():
    env = KheperaLightEnv(layout=OPEN_ROOM)
    _, info = env.reset(options={"start": (1000.0 - ROBOT_RADIUS - 10.0, 300.0, 0)})  # 10 mm from the wall
    *_, info = env.step(0)
    assert info["collision"]
    assert info["position"][0] == pytest.approx(1000.0 - ROBOT_RADIUS, abs=2 * COLLISION_SLOP)
    *_, info = env.step(2)  # turning in place next to the wall
    assert not info["collision"]
    *_, info = env.step(2)
    *_, info = env.step(0)  # and driving away from it
    assert not info["collision"]
    assert sweep_clearance(env.layout, *info["position"], 2) > ROBOT_RADIUS


# ------------------------------------------------------------- rendering
def test_render_rgb_array():
    env = KheperaLightEnv(room="shadow", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    assert frame.shape[0] > 100 and frame.shape[1] > 100
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) >= 5  # floor, walls, boxes, lamp, robot
    assert KheperaLightEnv(room="shadow").render() is None


def test_plot_paths_writes_png_atomically(tmp_path):
    layout = shadow_layout()
    paths = [np.array([[80, 80], [200, 80], [200, 120]]), np.array([[80, 520], [300, 520]])]
    out = tmp_path / "sub" / "paths.png"
    written = plot_paths(layout, paths, out, title="test", labels=["a", "b"])
    assert written == str(out)
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    assert [p.name for p in out.parent.iterdir()] == ["paths.png"]  # no temp file left behind


# ------------------------------------------------------------------ true state
def test_true_state_is_the_pose_cell_and_orientation():
    env = KheperaLightEnv(sensor_noise=0.05, motor_noise=0.05)
    obs, info = env.reset(seed=4)
    rng = np.random.default_rng(4)
    for _ in range(300):
        x, y = info["position"]
        assert info["true_state"] == (int(x // 27.5), int(y // 27.5), info["orientation"])
        assert all(isinstance(v, int) for v in info["true_state"])
        obs, reward, terminated, truncated, info = env.step(int(rng.integers(3)))


@pytest.mark.parametrize("start", [None, 0, 1, 2])
def test_noise_free_robot_stays_on_its_lattice_one_pose_per_cell(start):
    """Until its first contact the robot moves on its start's 27.5 mm lattice: a cell never holds two poses."""
    env = KheperaLightEnv()
    moved = reentries = 0
    for episode in range(15):
        rng = np.random.default_rng(episode)
        obs, info = env.reset(seed=episode, options=None if start is None else {"start": start})
        x0, y0 = info["position"]
        seen: dict[tuple, tuple[float, float]] = {}
        previous = None
        for _ in range(400):
            x, y = info["position"]
            # on the lattice: whole forward steps away from the start
            assert (x - x0) / FORWARD_STEP == pytest.approx(round((x - x0) / FORWARD_STEP), abs=1e-6)
            assert (y - y0) / FORWARD_STEP == pytest.approx(round((y - y0) / FORWARD_STEP), abs=1e-6)
            cell = info["true_state"][:2]
            reentries += cell in seen and cell != previous
            previous = cell
            assert math.dist(seen.setdefault(cell, (x, y)), (x, y)) < 1e-6, f"two poses in cell {cell}"
            obs, reward, terminated, truncated, info = env.step(int(rng.choice(3, p=[0.4, 0.3, 0.3])))
            if info["collision"]:
                break  # a contact stops the disc short: off the lattice from here on
            moved += 1
    assert moved >= 300 and reentries >= 30  # cells are re-entered often enough for the check to bite
