# EPOM-like reactive policy: 3x3 convs over the local window + goal offset + action mask, an FC
# layer, optional GRU (policy.gru=true), policy and value heads (vorl_trl.execution.policy).
defaults:
  - epom_schema
  - _self_

conv_channels: [16, 32]   # 11x11 -> 5x5 (stride 2) -> 3x3
conv_strides: [2, 1]
hidden: 128
gru: false
obs_radius: 5
goal_distance: true   # the window's goal-distance channel (README: reactive policy)
visited: true         # the robot's own-trail channel
