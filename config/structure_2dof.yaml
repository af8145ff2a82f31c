# The paper's verification structure (Figure 2): ground --k1-- m1 --PS-- m2 --k2-- ground.
structure:
  masses: [8.0e3, 9.0e3]            # kg
  springs:                           # NS linear springs [N/m]
    - {dofs: [ground, 0], k: 4.0e4}  # k1
    - {dofs: [ground, 1], k: 1.0e5}  # k2
  damping: {model: modal, zeta: 0.05}

specimen:                            # PS elements, one actuator each; du = u[1] - u[0]
  - name: act1
    dofs: [0, 1]
    hs_model: &bouc_wen              # the "real" specimen: Bouc-Wen with stiffness decay
      type: bouc_wen
      A: 4.0e5                       # N/m
      beta: 20.0                     # 1/m
      gamma: 10.0                    # 1/m
      n: 1.0
      degradation: {du1: 0.010, du2: 0.025, alpha: 0.80}
    cs_model:                        # the CS's ab initio model: same spring, no degradation
      <<: *bouc_wen
      degradation: null

ground_motion: {type: pulse, gamma_p: 2.41, nu: 2.56, t0: null}   # t0 null: starts at t = 0

simulation:
  dt: 0.001                          # s
  duration: 20.0                     # s: pulse plus free vibration
  integrator: central_difference     # or chen_ricles

actuator:                            # the emulated servo-actuator (ideal for --ideal)
  plant: lag
  tau: 0.001                         # s, first-order lag
  delay: 0.0                         # s, transport delay (plant: delay | lag_delay)
  stroke: 0.25                       # m
  velocity: 2.0                      # m/s
  force: 1.0e5                       # N

noise:                               # transducer noise (1 sigma)
  displacement_std: 1.0e-5           # m
  force_std: 10.0                    # N

bounds:                              # ground-motion parameter box (paper, Table 1)
  vp: [0.177, 0.607]                 # m/s
  tp: [0.957, 3.098]                 # s
