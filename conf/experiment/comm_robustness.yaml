# @package _global_
# Robustness to limited, delayed and lossy communication: each robot plans on its own
# map, maps and claims travel over the channel of vorl_trl/env/comm.py (comm=limited). 30 %
# static, D = 16; 40x40 / 4 robots and 80x80 / 16 robots; range R_c in {inf, 10} cells
# (Chebyshev), delay in {0, 5} steps, loss p in {0, 0.2, 0.5, 0.8}; VORL-EXPLORE (coupled +
# hybrid, frozen warm gate), VORL-A* with greedy, explore_lite + astar. 96 settings; the table's
# ± is the 95 % CI of the mean; the plot shows SR and EL against p per method.
#   vorl-eval +experiment=comm_robustness                       # 100 runs each
#   vorl-eval +experiment=comm_robustness runs=20               # fewer runs per setting
#   vorl-eval +experiment=comm_robustness 'experiment.select=["world=40x40/4, R=10, d=5"]'
#   vorl-eval +experiment=comm_robustness runs=2 experiment.scale=0.3 env.max_steps=30   # smoke
# The ideal channel (comm=ideal, the shared map) of the same worlds is Table I's D = 16 rows.
experiment:
  name: comm_robustness
  title: "Robustness to limited communication (30 % static, D = 16)"
  metrics: [sr, el, overlap, redundant, conflicts, messages_lost]
  spread: ci95
  axes:
    - name: world
      levels:
        - {label: "40x40/4, R=inf, d=0", overrides: [env=default, env.robots=4, env.dynamic_obstacles=16, comm=limited, comm.range=null, comm.delay=0]}
        - {label: "40x40/4, R=inf, d=5", overrides: [env=default, env.robots=4, env.dynamic_obstacles=16, comm=limited, comm.range=null, comm.delay=5]}
        - {label: "40x40/4, R=10, d=0", overrides: [env=default, env.robots=4, env.dynamic_obstacles=16, comm=limited, comm.range=10, comm.delay=0]}
        - {label: "40x40/4, R=10, d=5", overrides: [env=default, env.robots=4, env.dynamic_obstacles=16, comm=limited, comm.range=10, comm.delay=5]}
        - {label: "80x80/16, R=inf, d=0", overrides: [env=s80, env.robots=16, env.dynamic_obstacles=16, comm=limited, comm.range=null, comm.delay=0]}
        - {label: "80x80/16, R=inf, d=5", overrides: [env=s80, env.robots=16, env.dynamic_obstacles=16, comm=limited, comm.range=null, comm.delay=5]}
        - {label: "80x80/16, R=10, d=0", overrides: [env=s80, env.robots=16, env.dynamic_obstacles=16, comm=limited, comm.range=10, comm.delay=0]}
        - {label: "80x80/16, R=10, d=5", overrides: [env=s80, env.robots=16, env.dynamic_obstacles=16, comm=limited, comm.range=10, comm.delay=5]}
    - name: method
      levels:
        - {label: VORL-EXPLORE, overrides: [executor=hybrid, allocator=coupled, gate=warm_static]}
        - {label: VORL-A* (greedy), overrides: [executor=astar, allocator=greedy, gate=none]}
        - {label: explore_lite, overrides: [executor=astar, allocator=explore_lite, gate=none]}
    - name: p
      levels:
        - {label: "0", value: 0.0, overrides: [comm.loss=0.0]}
        - {label: "0.2", value: 0.2, overrides: [comm.loss=0.2]}
        - {label: "0.5", value: 0.5, overrides: [comm.loss=0.5]}
        - {label: "0.8", value: 0.8, overrides: [comm.loss=0.8]}
  plots:
    - {name: comm_robustness, kind: curves, metrics: [sr, el], x: p, series: method, facet: world}
  note: "comm=limited: per-robot maps, claims expire after comm.claim_ttl = 20 steps; redundant = cells a robot observed that were new to it but known to the team (share of its new cells); conflicts = reassignments to a cell a teammate's goal is; msgs lost = (sender, receiver) pairs in range whose message was lost, per episode."

hydra:
  run:
    dir: outputs/experiment/${experiment.name}/${now:%Y-%m-%d_%H-%M-%S}
