"""A reflex layer for the highway: brake or swerve when a collision is imminent in the ego lane.

It reads what ``ibrl/Highway-v0`` (:mod:`ibrl.envs.highway`) puts in ``info``:

- ``info["ttc"]``: three time-to-collision buckets, for the lane on the left,
  the ego's lane and the lane on the right (0 = imminent, higher = later;
  a lane that does not exist reads 0);
- ``info["lane"]`` (optional): the ego's lane index, 0 = leftmost.

The action codes are the env's (highway-env's ``DiscreteMetaAction`` ones:
0 LANE_LEFT, 1 IDLE, 2 LANE_RIGHT, 3 FASTER, 4 SLOWER), as constructor defaults.

Constructor arguments are stored unchanged (scikit-learn style) so Hydra can
build the layer from ``_target_`` and ``get_params`` can list them.
"""

from __future__ import annotations

from typing import Any

from ibrl.core.errors import ConfigError
from ibrl.core.params import Params
from ibrl.envs.highway import LANE_LEFT, LANE_RIGHT, SLOWER

__all__ = ["HighwayReflex"]

_PREFER = ("slower", "lane_change")


class HighwayReflex(Params):
    """Fires when the ego lane's ttc bucket is ``<= imminent_bucket``; abstains otherwise.

    When it fires it proposes, by ``prefer``:

    - ``"slower"`` (default): ``slower_action``, always;
    - ``"lane_change"``: a lane change to the safer of the two side lanes
      whose bucket is at least ``safe_bucket`` (ties go right, towards the
      lanes highway-env rewards), else ``slower_action``.  ``lanes_count``
      (optional) and ``info["lane"]`` rule out lanes off the road even if a
      caller's ``ttc`` did not mark them 0.

    Abstains when ``info`` has no ``"ttc"``.  ``activations`` counts the
    times it fired (reset it with ``reset_counts``).
    """

    def __init__(
        self,
        name: str = "reflex",
        imminent_bucket: int = 0,
        prefer: str = "slower",
        safe_bucket: int = 2,
        lanes_count: int | None = None,
        left_action: int = LANE_LEFT,
        right_action: int = LANE_RIGHT,
        slower_action: int = SLOWER,
    ):
        self.name = name
        self.imminent_bucket = imminent_bucket
        self.prefer = prefer
        self.safe_bucket = safe_bucket
        self.lanes_count = lanes_count
        self.left_action = left_action
        self.right_action = right_action
        self.slower_action = slower_action
        if prefer not in _PREFER:
            raise ConfigError(f"prefer must be one of {_PREFER}, got {prefer!r}")
        self.activations = 0

    def reset_counts(self) -> None:
        self.activations = 0

    def fires(self, ttc) -> bool:
        """Whether the buckets ``(left, ego, right)`` say a collision is imminent in the ego lane."""
        return int(ttc[1]) <= self.imminent_bucket

    def _lane_change(self, ttc, lane: int | None) -> int | None:
        left, right = int(ttc[0]), int(ttc[2])
        if lane is not None and lane <= 0:
            left = -1
        if lane is not None and self.lanes_count is not None and lane >= int(self.lanes_count) - 1:
            right = -1
        best = max(left, right)
        if best < self.safe_bucket:
            return None
        return self.right_action if right >= left else self.left_action

    def propose(self, obs: Any, info: dict) -> int | None:
        ttc = info.get("ttc") if isinstance(info, dict) else None
        if ttc is None:
            return None
        if len(ttc) != 3:
            raise ConfigError(f"info['ttc'] must hold 3 buckets (left, ego, right), got {len(ttc)}")
        if not self.fires(ttc):
            return None
        self.activations += 1
        if self.prefer == "lane_change":
            lane = info.get("lane")
            change = self._lane_change(ttc, None if lane is None else int(lane))
            if change is not None:
                return change
        return self.slower_action
