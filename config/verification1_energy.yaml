# Verification #1 of the paper: one discrepancy (energy) drives the search alone (j_max = 1).
experiment: structure_2dof.yaml     # structure, specimen, actuator, noise, bounds
protocol:
  n_init: 8                         # initial design size (4 d; the paper: 4)
  design: sobol                     # scrambled Sobol' (the engine's default: maximin)
  seed: 0
  stopping: evidence                # or: robust (previous default), paper (as published)
  tol: 0.01
  max_tests: 40                     # hard budget, initial design included
  min_tests: 10                     # never stop before this many tests
  patience: 2                       # the evidence must hold on this many iterations
  gap_tol: 0.05                     # (max UCB - max LCB of the tests) / mu* below this
  loo_z: 3.0                        # no test this many LOO stds above its LOO mean
  fill_tol: 0.3                     # every point of the box within this of a test (unit box)
  resolution: 0                     # no climb steps: lab noise makes them chase noise
                                    # (docs/protocol.md); the engine's default: 0.1
  polish_every: 0                   # spent EI: only missing evidence (engine default: 2)
  objectives: [energy]
  discrepancy: absolute             # or: relative
  n_candidates: 4096
  sampler: sobol
hs:
  ideal: false                      # emulated lab: actuator lag and sensor noise on
report:
  mc_grid: 40                       # Monte Carlo grid per axis for Figures 5-8
