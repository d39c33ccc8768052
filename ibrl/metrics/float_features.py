"""The warning a hard-match metric gives when its features are floats (exact equality then never matches)."""

from __future__ import annotations

import warnings


class FloatFeaturesWarning(UserWarning):
    """A hard-match metric was given non-integer (``Box``) features: its neighbourhoods will be empty."""


def warn_if_float_features(metric, chain) -> None:
    """Warn (once per call site, Python's default) when ``chain`` holds float features; say what to do instead."""
    if chain.feature_levels is None and chain.features_buf.dtype.kind == "f":
        warnings.warn(
            f"{type(metric).__name__}: the observations are floats (a Box space); exact matching on raw floats "
            "almost never matches, so every neighbourhood is empty and the agent learns nothing. Cut them into "
            "levels with agent.obs_bins=N (e.g. 8; see BinningEncoder), or use a kernel metric (metric=rbf, "
            "agent=kernel) or agent=mfec.",
            FloatFeaturesWarning,
            stacklevel=2,
        )
