# A 3-D SSTP: Verification #2 (all three discrepancies drive the search) over (Vp, Tp, gamma_p).
# The paper fixes the D&DK pulse's gamma_p at 2.41 (after a sensitivity study of its 2-DoF);
# here it is the third campaign parameter. Its range: the pulse is the modified
# Mavroeidis & Papageorgiou (2003, BSSA 93(3)) pulse of Dabaghi & Der Kiureghian (2017, EESD
# 46(13)), whose gamma (oscillatory character, the number of half cycles ~ 2 gamma) must
# exceed 1; the fitted near-fault records of both papers lie in about 1.5-3 (docs/protocol.md,
# "3-D campaigns"). Vp and Tp: the paper's Table 1.
experiment: structure_2dof.yaml     # structure, specimen, actuator, noise
bounds:
  vp: [0.177, 0.607]                # m/s (paper, Table 1)
  tp: [0.957, 3.098]                # s (paper, Table 1)
  gamma_p: [1.5, 2.7]               # - (literature ~1.5-3, cut at the stroke; paper: 2.41)
protocol:
  n_init: 12                        # initial design size (4 d)
  design: sobol                     # scrambled Sobol', as verification2.yaml
  seed: 0
  stopping: evidence
  tol: 0.01
  max_tests: 40                     # hard budget, initial design included
  min_tests: 16                     # never stop before this many tests
  patience: 2
  gap_tol: 0.05
  loo_z: 3.0
  fill_tol: 0.45                    # unit cube: every point within this of a test
  resolution: 0                     # no climb steps: lab noise (as verification2.yaml)
  polish_every: 0
  objectives: [peak_du, peak_r, energy]
  discrepancy: absolute
  n_candidates: 4096
  sampler: sobol
hs:
  ideal: false                      # emulated lab: actuator lag and sensor noise on
report:
  mc_grid: 25                       # Monte Carlo grid per axis: 25^3 = 15625 HS + CS runs
  scheduler: null                   # a Dask cluster's address (tcp://host:8786); null: local
