# EPOM-like reactive policy: 3x3 convs over the local window + goal offset + action mask, an FC
# layer, optional GRU (policy.gru=true), policy and value heads (vorl_trl.execution.policy).
defaults:
  - epom_schema
  - _self_

conv_channels: [8, 16, 16]   # 11x11 -> 9x9 -> 7x7 -> 5x5
hidden: 128
gru: false
obs_radius: 5
goal_distance: true   # the window's goal-distance channel (README: reactive policy)
visited: true         # the robot's own-trail channel
