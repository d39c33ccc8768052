# McCallum's update: every voter moves towards its own successor.
_target_: ibrl.agents.NSMUpdate
