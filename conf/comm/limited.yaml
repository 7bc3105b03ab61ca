# Per-robot maps exchanged over a limited, delayed and lossy channel (vorl_trl/env/comm.py).
# Allocation and execution read each robot's own map; frontiers and `done` stay on the union.
defaults:
  - comm_schema
  - _self_

name: limited
range: null       # R_c, Chebyshev cells between sender and receiver; null: unlimited
delay: 0          # steps from send to arrival (a message sent at t arrives at t + delay)
loss: 0.0         # probability that a (sender, receiver) link drops one step's message
relay: false      # forward over chains of in-range links within the step
bandwidth: null   # changed cells per message (oldest first, the rest queued); null: all
claim_ttl: 20     # a teammate's last received goal claim is dropped after this many steps
resync: 10        # every resync steps a robot queues its whole map again (recovers losses); 0: never
backend: auto     # numba on the CPU, the tensor functions elsewhere (identical results)
