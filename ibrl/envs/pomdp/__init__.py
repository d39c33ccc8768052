"""POMDP problems in Cassandra's ``.POMDP`` format, as gymnasium envs.

>>> from ibrl.envs.pomdp import PROBLEMS, POMDPEnv
>>> env = POMDPEnv(problem="tiger")
>>> env.model.n_states, env.model.n_actions, env.model.n_observations
(2, 3, 2)

- :func:`load_pomdp` / :func:`parse_pomdp` read a file / a text into a
  :class:`POMDPModel` (raising :class:`POMDPParseError` with file and line);
- :func:`write_pomdp` writes a model back as canonical ``.POMDP`` text;
- :class:`POMDPEnv` samples a model (``ibrl/POMDP-v0`` and the per-problem ids);
- :data:`PROBLEMS` lists the problem files shipped in
  :mod:`ibrl.envs.pomdp.problems`, with their env defaults.
"""

from ibrl.envs.pomdp.env import PROBLEMS, InvalidActionError, POMDPEnv, ProblemSpec, load_problem
from ibrl.envs.pomdp.model import POMDPModel, POMDPModelError
from ibrl.envs.pomdp.parser import POMDPParseError, POMDPRenormalisedWarning, load_pomdp, parse_pomdp
from ibrl.envs.pomdp.writer import write_pomdp

__all__ = [
    "load_pomdp",
    "parse_pomdp",
    "POMDPModel",
    "POMDPEnv",
    "write_pomdp",
    "PROBLEMS",
    "ProblemSpec",
    "load_problem",
    "POMDPParseError",
    "POMDPRenormalisedWarning",
    "POMDPModelError",
    "InvalidActionError",
]
