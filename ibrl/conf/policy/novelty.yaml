# Epsilon-greedy on Q + beta / sqrt(1 + n(a)), n(a) the familiarity of action a in the neighbourhood.
_target_: ibrl.agents.NoveltyBonus
