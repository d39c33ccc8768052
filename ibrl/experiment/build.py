"""Objects from config: the env, the agent and the arbiter, all by ``hydra.utils.instantiate``.

There is no if/else over names here: every config node names its class in
``_target_``.  The agent needs the env's spaces and the run's seed, which
only exist at run time, so they are passed to ``instantiate`` as keyword
arguments.
"""

from __future__ import annotations

import dataclasses
import importlib
import warnings
from typing import Any

import gymnasium
import numpy as np
from hydra.errors import InstantiationException
from hydra.utils import instantiate as hydra_instantiate
from omegaconf import DictConfig

from ibrl.agents.baselines import BehaviourAgent  # noqa: F401  (its old import path)
from ibrl.core.arbiter import Arbiter
from ibrl.core.errors import ConfigError, IbrlError, UnknownNameError
from ibrl.envs.wrappers import ActionRepeat


def instantiate(node: Any, **kwargs: Any) -> Any:
    """``hydra.utils.instantiate``, but an :class:`IbrlError` raised by the target comes out as itself.

    Hydra wraps whatever a target raises in an ``InstantiationException``
    (a multi-line message quoting the error's repr); ibrl's own errors
    already name the key or path at fault, so the command reports them as
    they are.  Any other error keeps Hydra's wrapper.
    """
    try:
        return hydra_instantiate(node, **kwargs)
    except InstantiationException as exc:
        cause = exc.__cause__
        while isinstance(cause, InstantiationException):
            cause = cause.__cause__
        if isinstance(cause, IbrlError):
            raise cause from None
        unexpected = unexpected_parameter(exc, cause)
        if unexpected is not None:
            raise unexpected from None
        raise


class UnexpectedParameter(ConfigError):
    """A config node gives its target a parameter the target does not take (``+metric.locl_weight=0.3``)."""


def unexpected_parameter(exc: Exception, cause: BaseException | None) -> ConfigError | None:
    """A ConfigError for a target called with a parameter it does not take (``+metric.locl_weight=``), else None.

    Names the target, the parameter and the nearest parameter it does take.
    """
    import difflib
    import inspect
    import re

    match = re.search(r"unexpected keyword argument '(\w+)'", str(cause))
    targets = re.findall(r"Error in call to target '([\w.]+)'", str(exc))
    if not isinstance(cause, TypeError) or match is None or not targets:
        return None
    from hydra.utils import get_object

    name, target = match.group(1), targets[-1]
    try:
        params = [p for p in inspect.signature(get_object(target)).parameters if p not in ("self", "args", "kwargs")]
    except Exception:  # noqa: BLE001 - the suggestion is a nicety
        params = []
    close = difflib.get_close_matches(name, params, n=1, cutoff=0.6)
    hint = f"did you mean {close[0]}?" if close else f"it takes {', '.join(params)}"
    return UnexpectedParameter(f"{target.rsplit('.', 1)[-1]} has no parameter {name!r} ({hint})")


def make_env(id: str, max_episode_steps: int | None = None, action_repeat: int = 1, **kwargs: Any) -> gymnasium.Env:
    """``gymnasium.make(id, **kwargs)``; ``None`` kwargs are dropped (the env's default applies).

    ``action_repeat > 1`` plays each action that many env steps
    (:class:`ibrl.envs.wrappers.ActionRepeat`, outside the time limit): a
    run's ``train.steps`` then counts decisions, each up to
    ``action_repeat`` env steps.

    ``max_episode_steps`` (``None``: the env's own) goes where the env's
    registration says: into its constructor kwargs when its ``EnvSpec``
    declares ``max_episode_steps`` there and no ``TimeLimit`` horizon of its
    own (the ``.POMDP`` ids, whose default depends on the problem),
    otherwise to gymnasium's ``TimeLimit`` (every other env, the Khepera's
    included).  ``id`` may be gymnasium's ``"module:EnvId"``: the module is
    imported first (it registers the id).

    Raises
    ------
    UnknownNameError
        If gymnasium has no env ``id`` (the message names ``env.id``).
    ConfigError
        If ``max_episode_steps`` is not an integer >= 1, the env does not
        take one of ``kwargs`` (a ``+env.<name>=`` override), or the module
        of a ``"module:EnvId"`` cannot be imported.
    """
    import ibrl.envs  # noqa: F401  (registers the ibrl/* ids)

    repeat = ActionRepeat.check(action_repeat)  # before the env is built
    kwargs = {k: v for k, v in kwargs.items() if v is not None}
    if ":" in id:  # gymnasium's "module:EnvId" form (e.g. highway_env:highway-fast-v0): the module registers the id
        module, id = id.split(":", 1)
        try:
            importlib.import_module(module)
        except ImportError as exc:
            raise ConfigError(f"env.id={module}:{id}: cannot import {module!r} ({exc})") from None
    try:
        spec = gymnasium.spec(id)
    except gymnasium.error.Error as exc:
        raise UnknownNameError(f"env.id={id}: {exc}") from None
    try:
        env = _make(spec, max_episode_steps, kwargs)
    except TypeError as exc:
        if "unexpected keyword argument" not in str(exc):
            raise
        raise ConfigError(f"env.id={id}: {exc}") from None
    return env if repeat == 1 else ActionRepeat(env, repeat)


def _make(spec: Any, max_episode_steps: int | None, kwargs: dict) -> gymnasium.Env:
    if max_episode_steps is None:
        return gymnasium.make(spec, **kwargs)
    if isinstance(max_episode_steps, bool) or not isinstance(max_episode_steps, int) or max_episode_steps < 1:
        raise ConfigError(f"max_episode_steps must be >= 1, got {max_episode_steps}")
    if spec.max_episode_steps is None and "max_episode_steps" in spec.kwargs:
        # gymnasium.make's own max_episode_steps is the TimeLimit's: the env's argument goes in the spec
        spec = dataclasses.replace(spec, kwargs={**spec.kwargs, "max_episode_steps": int(max_episode_steps)})
        return gymnasium.make(spec, **kwargs)
    return gymnasium.make(spec, max_episode_steps=int(max_episode_steps), **kwargs)


def build_env(env_cfg: DictConfig) -> gymnasium.Env:
    """The env described by ``env_cfg`` (a node with ``_target_``)."""
    env = instantiate(env_cfg, _convert_="all")
    if not isinstance(env, gymnasium.Env):
        raise TypeError(f"env config {env_cfg.get('_target_')} built a {type(env).__name__}, not a gymnasium.Env")
    return env


def build_agent(agent_cfg: DictConfig, env: gymnasium.Env, seed: int | None) -> Any:
    """The agent described by ``agent_cfg``, given the env's spaces and the run's seed.

    Raises
    ------
    IbrlError
        The agent's own error when it cannot run on ``env`` (wnnm on an env
        that marks no global features, ...), its message followed by the
        registered agents that can (:func:`agents_that_run_on`).
    """
    try:
        return instantiate(
            agent_cfg,
            observation_space=env.observation_space,
            action_space=env.action_space,
            seed=seed,
            _convert_="all",
        )
    except UnexpectedParameter:
        raise  # a typo in the config, not an agent that cannot run on this env
    except IbrlError as exc:
        working = agents_that_run_on(env)
        hint = f"agents that run on this env: {', '.join(f'agent={n}' for n in working)}" if working \
            else "no registered agent runs on this env"
        try:
            error = type(exc)(f"{exc} ({hint})")
        except TypeError:  # an error class with a constructor of its own
            error = ConfigError(f"{exc} ({hint})")
        raise error from exc


def agents_that_run_on(env: gymnasium.Env) -> list[str]:
    """The registered agents (``ibrl.agents.AGENTS``) that build on ``env``'s spaces and begin an episode of it.

    Tried one by one with their defaults (the error path of :func:`build_agent`
    only: it resets ``env``).  ``instance`` is left out: it is what the
    ``metric``/``update`` groups make of it, not one agent.
    """
    from ibrl.agents import AGENTS, make_agent

    try:
        obs, info = env.reset(seed=0)
    except Exception:  # noqa: BLE001 - an env that cannot reset: say only what builds
        obs = info = None
    working = []
    for name in AGENTS.names():
        if name == "instance":
            continue
        try:
            with warnings.catch_warnings():  # the user's run warns about its own agent, not about these
                warnings.simplefilter("ignore")
                agent = make_agent(name, env.observation_space, env.action_space, seed=0)
                if obs is not None:
                    agent.begin_episode(obs, info=info)
        except Exception:  # noqa: BLE001 - any failure means "not this one"
            continue
        working.append(name)
    return working


def build_arbiter(arbiter_cfg: DictConfig) -> Arbiter:
    """An :class:`~ibrl.core.Arbiter`: the config's ``layers`` in order, its ``reflex_penalty`` and ``penalise_proposal``."""
    layers = [instantiate(node, _convert_="all") for node in (arbiter_cfg.get("layers") or {}).values()]
    return Arbiter(layers, reflex_penalty=arbiter_cfg.get("reflex_penalty"),
                   penalise_proposal=bool(arbiter_cfg.get("penalise_proposal", False)))


def to_builtin(value: Any) -> Any:
    """numpy scalars/arrays to plain Python (for JSON and CSV)."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (tuple, list)):
        return [to_builtin(v) for v in value]
    return value
