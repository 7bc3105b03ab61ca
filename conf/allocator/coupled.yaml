# Eq. 4-6 with the robot's live fidelity p (paper IV-B): Voronoi cells, Phi = u - lambda(p) d - rho(p) r.
# Its values: the defaults of CoupledAllocatorConfig (vorl_trl/allocation/allocators.py); any field can be overridden.
defaults:
  - coupled_schema
  - _self_
