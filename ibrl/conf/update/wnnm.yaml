# The seed's eq. 2: every neighbour moves towards the current target, by similarity.
_target_: ibrl.agents.WNNMUpdate
