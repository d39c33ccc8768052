# One-step Q-learning on the previous instance alone.
_target_: ibrl.agents.QUpdate
