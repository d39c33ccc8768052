"""Writes tests/data/state_v4_54a291f.ckpt and its continuation, from a checkout of ibrl at commit 54a291f.

At that commit every metric kept its running state in its bound state except ``window_rbf``, whose bound
state ran a private copy of the metric (``HistoryState.worker``) holding the window embedding, the raw
windows, the points and the radius index in its own attributes.  The file holds window_kernel agents past
the scale's warm-up (so the radius index answers), without and with a capacity.  Each agent is then driven
further on the same observations, and the actions and Q values it gave are written to
``state_v4_54a291f.json``: tests/test_state_io.py loads the file with today's code and checks that every
agent goes on exactly so.  The observations and the drive are make_state_v3.py's.

Run from the old checkout's root: ``python tests/data/make_state_v4.py OUT_DIR``.
"""

import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from make_state_v3 import ACTIONS, BOX, drive, observations  # noqa: E402

from ibrl.agents import make_agent  # noqa: E402
from ibrl.core.persistence import save_state  # noqa: E402

CASES = {
    "window_rbf": ("window_kernel", BOX, {"metric": {"scale_warmup": 50}}),
    "window_rbf evicting": ("window_kernel", BOX, {"capacity": 60,
                                                   "metric": {"scale_warmup": 50, "scale_refresh": "doubling"}}),
}


def main(out_dir):
    agents, expected = {}, {}
    for case, (name, space, params) in CASES.items():
        params = {k: dict(v) if isinstance(v, dict) else v for k, v in params.items()}
        agent = make_agent(name, space, ACTIONS, seed=4, **params)
        drive(agent, observations(space, 200, 1), seed=2)
        agents[case] = agent
    save_state(f"{out_dir}/state_v4_54a291f.ckpt", {"agents": agents}, meta={"written_by": "ibrl 0.1.0 at 54a291f"})
    for case, agent in agents.items():
        expected[case] = drive(agent, observations(CASES[case][1], 120, 3), seed=5, record=True)
    with open(f"{out_dir}/state_v4_54a291f.json", "w") as f:
        json.dump(expected, f)


if __name__ == "__main__":
    main(sys.argv[1])
