# Verification #2 of the paper: all three discrepancies drive the search together (j_max = 3).
experiment: structure_2dof.yaml     # structure, specimen, actuator, noise, bounds
protocol:
  n_init: 4                         # Sobol' initial design
  seed: 0
  stopping: robust                  # or: paper (max EI/mu* < tol, as published)
  tol: 0.01
  max_tests: 40                     # hard budget, initial design included
  min_tests: 10                     # robust rule: never stop before this many tests
  patience: 4                       # robust rule: EI/mu* < 0.4 tol on this many iterations
  objectives: [peak_du, peak_r, energy]
  discrepancy: absolute             # or: relative
  n_candidates: 4096
  sampler: sobol
hs:
  ideal: false                      # emulated lab: actuator lag and sensor noise on
report:
  mc_grid: 40                       # Monte Carlo grid per axis for Figures 5-8
