_target_: ibrl.agents.Softmax
