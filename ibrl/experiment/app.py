"""The ``ibrl`` command (Hydra 1.3): compose the config, then train and evaluate.

Examples::

    ibrl                                    # the Khepera paper experiment with WNNM
    ibrl agent=nsm seed=3
    ibrl agent=wnnm metric.local_weight=0.25
    ibrl agent=instance metric=rbf update=wnnm env=khepera_continuous
    ibrl -m agent=wnnm,nsm seed='range(10)' hydra/launcher=joblib
    ibrl resume=outputs/2025-01-01/12-00-00

The configs ship inside the package (``ibrl.conf``), so the command works
from any directory after a plain ``pip install``.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.core.override_parser.overrides_parser import OverridesParser
from omegaconf import DictConfig, OmegaConf

from ibrl.core.errors import ConfigError
from ibrl.experiment import checkpoint as ckpt
from ibrl.experiment.run import Run
from ibrl.experiment.plugins import register_plugin_nodes
from ibrl.experiment.schema import Config, register_configs

log = logging.getLogger("ibrl")

#: On resume, only these keys may be changed on the command line (they do not alter what was learned).
RESUMABLE_PREFIXES = ("train.", "output.", "hydra.")


def register() -> None:
    """Schemas and plugin nodes into the ConfigStore, and ibrl's search-path plugin into Hydra (idempotent).

    Hydra discovers ``hydra_plugins.ibrl_config`` by walking the ``hydra_plugins``
    namespace, which misses it in an editable install (``pip install -e .``: the
    package is behind an import hook, not on a path); without it a plain YAML part
    is matched to its node by Hydra's deprecated same-name schema matching (a
    warning per part) instead of read through the node.  Registering the class
    here makes both installs compose the same way.
    """
    from hydra.core.plugins import Plugins

    from hydra_plugins.ibrl_config import IbrlGeneratedConfigs

    register_configs()
    register_plugin_nodes()
    Plugins.instance().register(IbrlGeneratedConfigs)


def resume_config(run_dir: Path, payload_config: dict, overrides: list[str]) -> DictConfig:
    """The stored config of ``run_dir`` with the ``train.*``/``output.*`` overrides of this invocation."""
    cfg = OmegaConf.merge(OmegaConf.structured(Config), payload_config)
    cfg.train.stop_at = None
    parsed = OverridesParser.create().parse_overrides(overrides)
    rejected = []
    for o in parsed:
        key = o.key_or_group
        if key == "resume" or key.startswith("hydra.") or key.startswith("hydra/"):
            continue
        if not key.startswith(RESUMABLE_PREFIXES):
            rejected.append(o.input_line)
            continue
        OmegaConf.update(cfg, key, o.value(), merge=True)
    if rejected:
        raise ConfigError(
            f"resume={run_dir}: the run keeps its own config; only train.* and output.* may change, "
            f"got {', '.join(rejected)}"
        )
    return cfg


def execute(cfg: DictConfig, out_dir: Path, overrides: list[str] | None = None) -> dict | None:
    """Run ``cfg`` into ``out_dir``, or continue ``cfg.resume`` in its own directory."""
    if cfg.resume:
        run_dir = Path(cfg.resume).expanduser().resolve()
        path = run_dir / ckpt.FILENAME
        payload, meta = ckpt.load_checkpoint(path)
        run_cfg = resume_config(run_dir, payload["config"], overrides or [])
        for stale in run_dir.glob(".*.tmp"):  # temp files of a write cut short by a kill (never renamed)
            log.info("removing %s, left by a write the previous run did not finish", stale.name)
            stale.unlink(missing_ok=True)
        state = payload["state"]
        if state.step >= int(run_cfg.train.steps) and (run_dir / "metrics.json").exists():
            log.info("%s already finished %d steps; nothing to do (extend with train.steps=N)", run_dir, state.step)
            return None
        # Hydra logs into this invocation's own output dir; the resumed run's log belongs with the run.
        handler = logging.FileHandler(run_dir / "ibrl.log", mode="a", encoding="utf-8")
        handler.setFormatter(logging.Formatter("[%(asctime)s][%(name)s][%(levelname)s] - %(message)s"))
        logging.getLogger().addHandler(handler)
        try:
            log.info("resuming %s from step %d (written by ibrl %s)", run_dir, meta.get("step"), meta.get("ibrl_version"))
            return Run(run_cfg, run_dir, checkpoint=payload).execute()
        finally:
            logging.getLogger().removeHandler(handler)
            handler.close()
    return Run(cfg, out_dir).execute()


@hydra.main(version_base="1.3", config_path="pkg://ibrl.conf", config_name="config")
def _hydra_main(cfg: DictConfig) -> float | None:
    hc = HydraConfig.get()
    metrics = execute(cfg, Path(hc.runtime.output_dir), list(hc.overrides.task))
    return None if metrics is None else metrics.get("eval_return_mean")


def main() -> None:
    """Console-script entry point."""
    register()
    _hydra_main()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
