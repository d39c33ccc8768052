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


def check_run_settings(cfg: DictConfig) -> None:
    """Out-of-range ``seed``, ``train.*`` and ``eval.*`` values raise ConfigError naming each key, before a run starts.

    (The schema checks types; the boxes, and an env's figures hook with the
    ``eval.figures`` options, check their own parameters when built.)
    ``seed: null`` is allowed: the run draws one and records it.
    """
    problems = []
    for key, low, nullable in INTEGER_SETTINGS:
        value = OmegaConf.select(cfg, key, default=None)
        if value is None and (nullable or key == "seed"):  # seed: null draws one
            continue
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            problems.append(f"{key} must be an integer >= {low}{' or null' if nullable else ''}, got {value!r}")
    if problems:
        raise ConfigError("bad run settings: " + "; ".join(problems))
