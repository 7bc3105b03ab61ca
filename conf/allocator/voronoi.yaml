# Eq. 4 with p fixed at 1 (no fidelity coupling): Voronoi cells, Phi = u - lambda0 d - rho0 r.
# Its values: the defaults of VoronoiAllocatorConfig (vorl_trl/allocation/allocators.py); any field can be overridden.
defaults:
  - voronoi_schema
  - _self_
