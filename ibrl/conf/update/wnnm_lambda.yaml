# Eq. 2 with eligibility traces over neighbourhoods (naive Q(lambda); `watkins` cuts after exploring).
_target_: ibrl.agents.WNNMLambdaUpdate
