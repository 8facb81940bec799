# The paper's team, graph and formation on a realistic F450-class airframe, every fidelity effect on,
# faults the feasibility check calls attainable.  Validate with: quadsim validate realistic_triangle
# Indices of quadrotors and rotors are 1-based.  models/f450/README.md gives every airframe number.
name: realistic_triangle
seed: 0
plant: mujoco
duration: 20.0                      # s
airframe: models/f450/f450.xml      # 1.4 kg, T/W = 2, drag-to-thrust 0.016 m; ctrl = c_T w^2 [N]

physics:
  timestep: 0.001                   # s
  contacts: false
  effects:
    motor_lag: {enabled: true, time_constant: 0.05}      # s, ESC + motor (models/f450/README.md)
    saturation: true                                      # 0 .. 6.867 N per rotor
    drag: {rotor_coefficient: 0.105, body_coefficient: 0.055}   # N s/m per rotor; N/(m/s)^2
    wind: {mean: [2.0, 1.0, 0.0], gusts: true, altitude: 10.0, wind_speed_6m: 3.0}   # m/s; Dryden, seeded
    noise: {position_std: 0.01, velocity_std: 0.02, euler_std: 0.005, euler_rate_std: 0.02, delay_steps: 1}

rates:
  attitude: 250.0                   # Hz, a flight stack's attitude loop
  position: 50.0                    # Hz

team:
  initial_positions:                # m, the paper's start
    - [2.25, 2.25, 1.00]
    - [-2.25, 3.38, 0.00]
    - [0.00, -3.38, 0.50]

leader:
  initial_state: [0.0, 0.0, 0.0, 1.0, 1.0, 1.0]

graph:
  adjacency:
    - [0, 0, 1]
    - [1, 0, 0]
    - [0, 1, 0]
  pin_gains: [1, 0, 0]

formation:
  pair_offsets:
    - {i: 1, j: 3, delta: [1.5, 3.75, 0.0]}
    - {i: 2, j: 1, delta: [-3.0, 0.75, 0.0]}
    - {i: 3, j: 2, delta: [1.5, -4.5, 0.0]}

controller:
  name: realloc                     # the best controller on the paper airframe
  effectiveness: {detector: {kind: cusum, arm: 2.0}}   # a sequential test (docs/detection.md), armed once the team has formed
  position: {Q: [250.0, 250.0, 250.0], Q_integral: [250.0, 250.0, 250.0]}   # integral action; Q from a 9-point search (docs/validation.md)
  attitude: {Q: [100.0, 100.0, 100.0]}

learning:
  wind: still                       # learn the airframe in still air; integral action takes the wind (docs/learning.md)
  interval: 0.04                    # s: 10 attitude periods at 250 Hz
  attitude:
    behaviour_gains: [2.0, 0.3]     # N per rad, N s per rad: b_tau is 10.5 here (41 on the paper airframe)
    reference_amplitude: 0.0025     # rad: Euler coupling into yaw (phi theta'' + phi' theta') is quadratic in roll/pitch,
                                    # yaw's own response linear and b_psi = 0.44 is 24x weaker than b_phi; that share (80 % at
                                    # 0.05 rad, 4 % here) and the learned gains' error scale with the amplitude
    exploration: {amplitude: [0.004, 0.004, 0.04]}  # N: scaled with the reference amplitude, for the same reason;
                                    # yaw 10x, so that its own response stands out of the roll/pitch coupling
    structure: per_axis             # one IRL per axis on [e; de; tau_d]: 9 unknowns each (docs/learning.md)
    reference_hold: 0.24            # s, a whole number of intervals
  position:
    reference_hold: 0.48            # s
    structure: per_axis             # x, y, z each on [e; de; integral of e] (+ v_r, affine) as their data need (docs/learning.md)

faults:                             # each attainable with T/W = 2 (hover needs rho > 0.5 on one rotor)
  - {quad: 1, rotor: 1, effectiveness: 0.7, time: 4.0}
  - {quad: 2, rotor: 2, effectiveness: 0.8, time: 4.0}
  - {quad: 3, rotor: 4, effectiveness: 0.6, time: 4.0}
