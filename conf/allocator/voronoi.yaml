# Eq. 4 with p fixed at 1 (no fidelity coupling): Voronoi cells, Phi = u - lambda0 d - rho0 r.
defaults:
  - voronoi_schema
  - _self_

repulsion_radius: 3  # R_u (paper)
sigma_x: 2.0         # range of the teammate-position term of eq. 5 (cells)
sigma_g: 2.0         # range of the teammate-goal term of eq. 5 (cells)
beta: 1.0            # goal term / position term
lambda0: 4.0         # distance weight at p = 1
lambda1: 4.0         # added distance weight at p = 0
rho0: 1.0            # repulsion weight at p = 1
rho1: 2.0            # added repulsion weight at p = 0
approach_unreachable: true   # robots cut off from F_t go re-observe dynamic-obstacle marks
