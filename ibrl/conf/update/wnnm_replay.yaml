# Eq. 2 online plus `sweeps` backward replays of each finished episode.
_target_: ibrl.agents.WNNMReplayUpdate
