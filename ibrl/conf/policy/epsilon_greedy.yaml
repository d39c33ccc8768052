_target_: ibrl.agents.EpsilonGreedy
