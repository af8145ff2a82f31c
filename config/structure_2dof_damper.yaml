# The paper's 2-DOF structure (Figure 2) with a damped PS: the Bouc-Wen spring and a viscous
# damper side by side between m1 and m2, one actuator. The HS specimen is the "real" device
# (degrading spring; damper C and alpha as measured); the CS has the damper's nominal
# (catalogue) law, so the discrepancy is physical. The damper is rate dependent: run this in
# real time (sstp hs-test --time-scale 1); see docs/performance.md.
structure:
  masses: [8.0e3, 9.0e3]            # kg
  springs:
    - {dofs: [ground, 0], k: 4.0e4}  # N/m
    - {dofs: [ground, 1], k: 1.0e5}
  damping: {model: modal, zeta: 0.05}

specimen:
  - name: act1
    dofs: [0, 1]
    hs_model:
      type: parallel
      parts:
        - &spring {type: bouc_wen, A: 4.0e5, beta: 20.0, gamma: 10.0, n: 1.0,
                   degradation: {du1: 0.010, du2: 0.025, alpha: 0.80}}
        - {type: viscous_damper, K: 5.0e6, C: 1.5e4, alpha: 0.35}   # as built
    cs_model:
      type: parallel
      parts:
        - {<<: *spring, degradation: null}
        - {type: viscous_damper, K: 5.0e6, C: 1.2e4, alpha: 0.30}   # nominal

ground_motion: {type: pulse, gamma_p: 2.41, nu: 2.56, t0: null}

simulation:
  dt: 0.005                          # s: 5 servo ticks per NS step (N = 5, docs/performance.md)
  duration: 20.0                     # s
  integrator: central_difference

actuator:                            # 20 ms: 5 ms lag + 15 ms transport delay (wall time)
  plant: lag_delay
  tau: 0.005
  delay: 0.015
  stroke: 0.25
  velocity: 2.0
  force: 1.0e5

noise:
  displacement_std: 1.0e-5
  force_std: 10.0

compensation: {method: polynomial, delay: 0.02, order: 2, window: 8}   # delay in wall time

bounds:
  vp: [0.177, 0.607]
  tp: [0.957, 3.098]
