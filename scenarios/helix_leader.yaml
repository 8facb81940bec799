# circle_leader with a climb: the leader flies a helix, a circle of 5 m radius about the z-axis at
# 1 m/s (ω = 0.2 rad/s) climbing at 0.2 m/s, and no fault.  The learned policies are
# tracking laws for a reference of constant velocity; the leader's acceleration (0.2 m/s², towards
# the centre) is fed forward from A_p0, which every quadrotor knows (docs/scenario.md,
# "A manoeuvring leader").  `--set controller.reference_feedforward=false` flies the feedback alone.
name: helix_leader
seed: 0
plant: mujoco                       # mujoco | paper
duration: 40.0                      # s: the transient is over by ~15 s; steady_rms_error_m is over the last 10 s
airframe: models/paper_quad/paper_quad.xml   # m = 1 kg, J = diag(4,4,8)e-3, b_p = 1, b_tau = (41,41,113)

physics:
  timestep: 0.001
  integrator: Euler
  contacts: false
  paper_attitude_model: constant

rates:
  attitude: 200.0                   # Hz
  position: 50.0                    # Hz

team:
  initial_positions:                # m: each quadrotor at its slot p_0(0) + δ_i, at rest
    - [6.5, 1.0, 0.0]
    - [3.5, 1.75, 0.0]
    - [5.0, -2.75, 0.0]

leader:
  # dp/dt = v, dv/dt = −ω² [x, y, 0] with ω² = 0.04: a circle about the z-axis; ż = 0.2 m/s constant
  dynamics:
    - [0.0, 0.0, 0.0, 1.0, 0.0, 0.0]
    - [0.0, 0.0, 0.0, 0.0, 1.0, 0.0]
    - [0.0, 0.0, 0.0, 0.0, 0.0, 1.0]
    - [-0.04, 0.0, 0.0, 0.0, 0.0, 0.0]
    - [0.0, -0.04, 0.0, 0.0, 0.0, 0.0]
    - [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  initial_state: [5.0, 0.0, 0.0, 0.0, 1.0, 0.2]   # p_0(0) = [5, 0, 0] m, dp_0(0) = [0, 1, 0.2] m/s: radius 5 m, 1 m/s, climbing 0.2 m/s

graph:                              # the paper's ring: 1 hears 3, 2 hears 1, 3 hears 2; only 1 hears the leader
  adjacency:
    - [0, 0, 1]
    - [1, 0, 0]
    - [0, 1, 0]
  pin_gains: [1, 0, 0]

formation:
  pair_offsets:                     # the paper's triangle: δ_1 = [1.5, 1.0, 0], δ_2 = [-1.5, 1.75, 0], δ_3 = [0, -2.75, 0]
    - {i: 1, j: 3, delta: [1.5, 3.75, 0.0]}
    - {i: 2, j: 1, delta: [-3.0, 0.75, 0.0]}
    - {i: 3, j: 2, delta: [1.5, -4.5, 0.0]}

observer:
  gain: 80.0
  initial_state: own_offset         # ς_i(0) = δ̄_i

controller:
  name: nominal                     # the learned policies, no fault to compensate
  policy: learned
  position:
    Q: [10.0, 10.0, 10.0]
    R: [1.0, 1.0, 1.0]
    alpha: 0.1
  attitude:
    Q: [100.0, 100.0, 100.0]
    R: [1.0, 1.0, 1.0]
    alpha: 0.1
  reference_feedforward: true       # a_r = [A_p0 (ς_i − δ̄_i)]_3:6, times u_hover / g

learning:
  interval: 0.05

faults: []
