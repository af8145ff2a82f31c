# An SSTP campaign whose NS is a lab's OpenSees model (docs/opensees.md): per test the
# supervisor runs ns.opensees with the test's ground motion; the HS's genericClient talks to
# `sstp site` in front of the lab, the CS's to a site whose backend is the specimen's numerical
# model (the experiment's cs_model). Otherwise the same keys as config/verification2.yaml.
experiment: ../structure_2dof.yaml  # the PS, actuator, noise, bounds, dt and duration
ns:
  opensees: two_dof.py              # relative to this file; must use the experiment's structure
protocol:
  n_init: 8
  design: minimax
  seed: 0
  stopping: evidence
  tol: 0.01
  max_tests: 40
  min_tests: 10
  patience: 2
  gap_tol: 0.05
  loo_z: 3.0
  fill_tol: 0.3
  resolution: 0.2
  polish_every: 0
  objectives: [peak_du, peak_r, energy]
  discrepancy: absolute
  n_candidates: 4096
  sampler: sobol
hs:
  ideal: false
report:
  mc_grid: 40
