# An SSTP campaign on the damper experiment (issue 21): the HS is the "real" damped specimen,
# the CS its nominal model. The damper is rate dependent: run in real time,
#   sstp campaign --config config/verification_damper.yaml --time-scale 1 --out runs/damper
experiment: structure_2dof_damper.yaml
protocol:
  n_init: 8
  design: sobol
  seed: 0
  stopping: evidence
  tol: 0.01
  max_tests: 24                     # ~25 s per real-time test here
  min_tests: 10
  patience: 2
  gap_tol: 0.05
  loo_z: 3.0
  fill_tol: 0.3
  resolution: 0
  polish_every: 0
  objectives: [peak_du, peak_r, energy]
  discrepancy: absolute
  n_candidates: 4096
  sampler: sobol
hs:
  ideal: false
report:
  mc_grid: 40
