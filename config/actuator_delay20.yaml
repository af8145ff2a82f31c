# The paper's 2-DOF structure through a 20 ms actuator (5 ms lag + 15 ms transport delay)
# with polynomial delay compensation; see docs/performance.md.
structure:
  masses:
  - 8000.0
  - 9000.0
  springs:
  - dofs:
    - ground
    - 0
    k: 40000.0
  - dofs:
    - ground
    - 1
    k: 100000.0
  damping:
    model: modal
    zeta: 0.05
    modes:
    - 1
    - 2
  ground_influence: null
specimen:
- name: act1
  dofs:
  - 0
  - 1
  hs_model:
    type: bouc_wen
    A: 400000.0
    beta: 20.0
    gamma: 10.0
    n: 1.0
    degradation:
      du1: 0.01
      du2: 0.025
      alpha: 0.8
  cs_model:
    type: bouc_wen
    A: 400000.0
    beta: 20.0
    gamma: 10.0
    n: 1.0
    degradation: null
ground_motion:
  type: pulse
  gamma_p: 2.41
  nu: 2.56
  t0: null
simulation:
  dt: 0.001
  duration: 20.0
  integrator: central_difference
  substeps: null
actuator:
  plant: lag_delay
  tau: 0.005
  delay: 0.015
  stroke: 0.25
  velocity: 2.0
  force: 100000.0
noise:
  displacement_std: 1.0e-05
  force_std: 10.0
compensation:
  method: polynomial
  delay: 0.02
  order: 2
  window: 8
bounds:
  vp:
  - 0.177
  - 0.607
  tp:
  - 0.957
  - 3.098
