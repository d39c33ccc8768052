"""Writes tests/data/state_v3_769be7c.ckpt and its continuation, from a checkout of ibrl at commit 769be7c.

That commit is the last whose metrics carried their running state in their own attributes (before
``metric.bind(chain)``).  The file holds instance agents whose metric state takes every form it had
then: nsm on the dense path, nsm after the top-K path took over (without and with a capacity), nsm
evicting on the dense path, wnnm with packed local features, and the kernel metrics rbf and
window_rbf.  Each agent is then driven further on the same observations, and the actions and Q
values it gave are written to ``state_v3_769be7c.json``: tests/test_state_io.py loads the file with
today's code and checks that every agent goes on exactly so.

Run from the old checkout's root: ``python tests/data/make_state_v3.py OUT_DIR``.
"""

import json
import sys

import gymnasium as gym
import numpy as np

from ibrl.agents import make_agent
from ibrl.core import mark_global_features
from ibrl.core.persistence import save_state

DISCRETE = mark_global_features(gym.spaces.MultiDiscrete([3, 2, 2]), (0,))
BOX = gym.spaces.Box(-1.0, 1.0, shape=(2,))
ACTIONS = gym.spaces.Discrete(3)

CASES = {
    "nsm dense": ("nsm", DISCRETE, {}, None),
    "nsm top-K": ("nsm", DISCRETE, {"metric": {"match_reward": False}}, 0),
    "nsm evicting": ("nsm", DISCRETE, {"capacity": 60, "metric": {"match_reward": False}}, None),
    "nsm evicting top-K": ("nsm", DISCRETE, {"capacity": 60, "metric": {"match_reward": False}}, 0),
    "wnnm local": ("wnnm", DISCRETE, {}, None),
    "rbf": ("kernel", BOX, {}, None),
    "window_rbf": ("window_kernel", BOX, {}, None),
}


def observations(space, n, seed):
    rng = np.random.default_rng(seed)
    if isinstance(space, gym.spaces.Box):
        return [np.round(rng.uniform(-1, 1, size=2), 1) for _ in range(n)]
    return [rng.integers(0, space.nvec) for _ in range(n)]


def drive(agent, obs_stream, seed, record=False):
    rng = np.random.default_rng(seed)
    out = []
    action = agent.begin_episode(obs_stream[0])
    for j, obs in enumerate(obs_stream[1:], 1):
        done = j % 25 == 0
        action = agent.step(obs, float(rng.integers(0, 2)), done, False)
        if record:
            out.append([int(action), agent.action_values().tolist()])
        if done:
            action = agent.begin_episode(obs)
    return out


def main(out_dir):
    agents, expected = {}, {}
    for case, (name, space, params, after) in CASES.items():
        params = {k: dict(v) if isinstance(v, dict) else v for k, v in params.items()}
        agent = make_agent(name, space, ACTIONS, seed=4, **params)
        if after is not None:
            agent.metric.top_k_after_candidates = after
        drive(agent, observations(space, 200, 1), seed=2)
        agents[case] = agent
    save_state(f"{out_dir}/state_v3_769be7c.ckpt", {"agents": agents}, meta={"written_by": "ibrl 0.1.0 at 769be7c"})
    for case, agent in agents.items():
        expected[case] = drive(agent, observations(CASES[case][1], 120, 3), seed=5, record=True)
    with open(f"{out_dir}/state_v3_769be7c.json", "w") as f:
        json.dump(expected, f)


if __name__ == "__main__":
    main(sys.argv[1])
