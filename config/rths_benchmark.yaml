# The RTHS benchmark control problem (Silva, Gomez, Dyke et al. 2020) as coded in
# FermandoisLab/RobustAMBCvRTHS, "1. AMB_Linear/AMB_L_1_vRTHS.m" (docs/rths.md): a 3-storey
# reference structure whose first storey's spring is a specimen under a servo-hydraulic
# actuator. One test: El Centro at 50 % through uncertain plant 0, AMB-compensated.
#   sstp simulate --config config/rths_benchmark.yaml            # offline
#   sstp hs-test  --config config/rths_benchmark.yaml --time-scale 1   # over DDS, real time
#                 (docs/rths.md, "Real time over DDS")
#   python bench/rths.py                                         # the scorecard

structure:
  # The reference structure: 3 x 1000 kg, K_ref = 1e7 [[2.6055, -2.3134, 0.5937],
  # [-2.3134, 3.2561, -1.4420], [0.5937, -1.4420, 0.9267]] N/m, 5 % modal damping of (M, K_ref).
  # Masses and damping are the whole structure's: the code takes the PS's measured share out
  # of the NS (the plant's me and ce below, each plant's stiffness draw). The stiffness is the
  # NS's own: K_ref less the specimen's ke = 1.19e6 N/m at storey 1 (2.6055e7 - 1.19e6 =
  # 2.4865e7), so that NS + specimen is K_ref exactly.
  masses: [1000.0, 1000.0, 1000.0]                    # kg
  stiffness:                                          # N/m, the NS's
    - [2.4865e7, -2.3134e7, 0.5937e7]
    - [-2.3134e7, 3.2561e7, -1.4420e7]
    - [0.5937e7, -1.4420e7, 0.9267e7]
  damping: {model: modal, zeta: 0.05}

specimen:                             # the experimental substructure: storey 1's spring
  - name: act1
    dofs: [ground, 0]
    hs_model: {type: linear, k: 1.19e6}               # N/m
    cs_model: {type: linear, k: 1.19e6}

ground_motion:                        # config/ground_motions/PROVENANCE.md: where to get it
  type: record
  file: ElCentroAccelNoScaling.mat    # in $SSTP_RECORDS, else config/ground_motions/
  sha256: bebbf17a168a213537fda430e3cd8dd644e08994ced5290c7e5b294fceb081cc
  scale: 0.5                          # the benchmark's 50 %

simulation:
  dt: 0.001                           # s: the NS at 1 kHz (the plant keeps its 4096 Hz inside)
  duration: 41.18                     # s: the record (El Centro: 2060 samples of 0.02 s)
  integrator: central_difference

actuator:
  plant: servo_hydraulic              # the benchmark's transfer system, nominal values
  servo_hydraulic:
    a1b0: 2.13e13
    a2: 4.23e6
    a3: 3.3
    b1: 425.0
    b2: 1.0e5
    me: 29.1                          # kg, the specimen's mass (its load cell measures it)
    ce: 114.6                         # N s/m, the specimen's damping
    rate_hz: 4096.0                   # the plant's own clock
    saturation: 3.8                   # D/A limit (command units)
    quantization_bits: 18
    uncertainty: {a3: 1.3, b1: 3.3, b2: 3.3e3, ke: 5.0e4}   # 1 sigma
    seed: 0                           # plant i of a batch: seed + i; null = the nominal plant
  stroke: 0.05                        # m (the reference's peak is 6 mm at Kobe 50 %)
  velocity: 1.0                       # m/s: 6x the records' peak target rate (0.17 m/s, Kobe 50 %)
  force: 1.0e5                        # N

noise:                                # the benchmark's transducers: power P at 1/4096 s
  displacement_std: 1.6e-5            # m: sqrt(6.25e-14 * 4096)
  force_std: 2.17976                  # N: sqrt(1.16e-3 * 4096)

compensation:                         # AMB (Galmez & Fermandois 2022): calibrated gains,
  method: amb                         # started from the load system's model without specimen
  amb_gains: [8.4, 6.2, 2.1, 0.8]     # log10 Gamma (AMB_L_1_vRTHS.m)
  # the inverse of its third-order Gp (me = ce = 0, ke = 1): den / a1b0, lowest power first
  amb_initial: [1.0000000154929578, 0.019859159690258216, 8.440142855868544e-05,
                1.9859159624413146e-07]

servo:
  rate_hz: 1000.0                     # the PS's servo clock in real time: one tick per step
