# Two-storey frame with rigid floors (the paper's Figure 1, after McCrum and Williams 2016):
# the NS holds the floor masses and damping; the PS is the columns of both storeys, loaded by
# two actuators (storey drifts). No NS springs: all stiffness is physical.
structure:
  masses: [8.0e3, 6.0e3]              # kg, floors 1 and 2
  springs: []
  damping: {model: rayleigh, zeta: 0.05, modes: [1, 2]}

specimen:
  - name: storey1                      # du = u[0] - ground
    dofs: [ground, 0]
    hs_model: &columns1
      type: bouc_wen
      A: 6.0e5
      beta: 20.0
      gamma: 10.0
      n: 1.0
      degradation: {du1: 0.010, du2: 0.025, alpha: 0.80}
    cs_model: {<<: *columns1, degradation: null}
  - name: storey2                      # du = u[1] - u[0]
    dofs: [0, 1]
    hs_model: &columns2
      type: bouc_wen
      A: 4.0e5
      beta: 20.0
      gamma: 10.0
      n: 1.0
      degradation: {du1: 0.010, du2: 0.025, alpha: 0.80}
    cs_model: {<<: *columns2, degradation: null}

ground_motion: {type: pulse}
simulation: {dt: 0.001, duration: 20.0, integrator: chen_ricles}
actuator: {plant: lag, tau: 0.001, stroke: 0.25, velocity: 2.0, force: 1.0e5}
noise: {displacement_std: 1.0e-5, force_std: 10.0}
