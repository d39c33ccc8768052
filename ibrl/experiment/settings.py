"""Validation of a run's own settings (``seed``, ``train.*``, ``eval.*``) before it starts."""

from __future__ import annotations

from omegaconf import DictConfig, OmegaConf

from ibrl.core.errors import ConfigError

#: run settings that must be integers >= a bound: (key, lowest value, null allowed)
INTEGER_SETTINGS = (
    ("seed", 0, False), ("train.steps", 0, False), ("train.eval_interval", 0, False),
    ("train.checkpoint_interval", 0, False), ("train.log_interval", 0, False), ("train.eval_episodes", 1, True),
    ("train.stop_at", 0, True), ("eval.episodes", 1, False), ("eval.max_steps", 1, True),
)


#: What a mandatory key (``???`` in its YAML) means, for the error when it is not given.
MANDATORY_HINTS = {
    "env.path": "the .POMDP file to run, e.g. ibrl env=pomdp_file env.path=/path/to/problem.POMDP",
    "env.id": "a gymnasium id, e.g. ibrl env=gym env.id=CartPole-v1 (or module:EnvId for your own env)",
}


def check_mandatory_values(cfg: DictConfig) -> None:
    """A key left at ``???`` (``env.path`` of ``env=pomdp_file``) raises ConfigError naming it and what it wants."""
    missing = sorted(OmegaConf.missing_keys(cfg))
    if missing:
        raise ConfigError("; ".join(f"{key} is not set: {MANDATORY_HINTS.get(key, f'give it on the command line, {key}=...')}"
                                    for key in missing))


def check_run_settings(cfg: DictConfig) -> None:
    """Out-of-range ``seed``, ``train.*`` and ``eval.*`` values raise ConfigError naming each key, before a run starts.

    (The schema checks types; the boxes, and an env's figures hook with the
    ``eval.figures`` options, check their own parameters when built.)
    ``seed: null`` is allowed: the run draws one and records it.
    """
    check_mandatory_values(cfg)
    problems = []
    for key, low, nullable in INTEGER_SETTINGS:
        value = OmegaConf.select(cfg, key, default=None)
        if value is None and (nullable or key == "seed"):  # seed: null draws one
            continue
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            problems.append(f"{key} must be an integer >= {low}{' or null' if nullable else ''}, got {value!r}")
    budget = OmegaConf.select(cfg, "train.eval_budget", default=None)
    if budget is not None and (isinstance(budget, bool) or not isinstance(budget, (int, float)) or budget <= 0):
        problems.append(f"train.eval_budget must be a positive fraction of the training steps or null, got {budget!r}")
    seconds = OmegaConf.select(cfg, "train.checkpoint_seconds", default=0.0)
    if isinstance(seconds, bool) or not isinstance(seconds, (int, float)) or not seconds >= 0 or seconds == float("inf"):
        problems.append(f"train.checkpoint_seconds must be a number of seconds >= 0 (0: no time cadence), got {seconds!r}")
    if problems:
        raise ConfigError("bad run settings: " + "; ".join(problems))
