# Section 4 of Zhao, Liu, Lewis: three quadrotors form a triangle around a virtual leader
# moving at constant velocity; one rotor of each loses effectiveness at t_s = 4 s.
# Every number of docs/paper-notes.md §4 is here; every choice the paper leaves open (E7)
# is marked "choice" with the reason.  Indices of quadrotors and rotors are 1-based.
name: network_lossy
seed: 0
plant: mujoco                       # mujoco | paper
duration: 20.0                      # s  (choice: the paper shows ~20 s)
airframe: models/paper_quad/paper_quad.xml   # m = 1 kg, J = diag(4,4,8)e-3, b_p = 1, b_tau = (41,41,113)

physics:
  timestep: 0.001                   # s  (choice: 1 kHz; halving it changes errors < 5 %, see tests)
  integrator: Euler                 # MuJoCo's semi-implicit Euler
  contacts: false                   # quadrotor 2 starts at z = 0: no floor contact in the paper
  paper_attitude_model: constant    # constant J_Theta, as (1) writes it (E15)

rates:
  attitude: 200.0                   # Hz (choice: 10x the attitude bandwidth of ~3 Hz)
  position: 50.0                    # Hz (choice: 25x the position bandwidth of ~0.3 Hz)

team:
  initial_positions:                # m (Section 4); velocities, angles, rates 0
    - [2.25, 2.25, 1.00]
    - [-2.25, 3.38, 0.00]
    - [0.00, -3.38, 0.50]

leader:
  # A_p0 = [[0, I3], [0, 0]]: constant velocity (the default when `dynamics` is omitted)
  initial_state: [0.0, 0.0, 0.0, 1.0, 1.0, 1.0]   # p_0(0) = 0 m, dp_0(0) = [1, 1, 1] m/s

graph:
  adjacency:                        # w_13 = w_21 = w_32 = 1 (row i: whom quadrotor i hears)
    - [0, 0, 1]
    - [1, 0, 0]
    - [0, 1, 0]
  pin_gains: [1, 0, 0]              # rho_1 = 1: only quadrotor 1 hears the leader

formation:
  pair_offsets:                     # m (Section 4)
    - {i: 1, j: 3, delta: [1.5, 3.75, 0.0]}
    - {i: 2, j: 1, delta: [-3.0, 0.75, 0.0]}
    - {i: 3, j: 2, delta: [1.5, -4.5, 0.0]}
  # delta_i (needed because quadrotor 1 is pinned) is solved with sum(delta_i) = 0: the triangle's
  # centroid on the leader (E6): delta_1 = [1.5, 1.0, 0], delta_2 = [-1.5, 1.75, 0], delta_3 = [0, -2.75, 0].

observer:
  gain: 80.0                        # gamma_i (Section 4)

controller:
  name: realloc                     # the re-allocating controller (the paper scenario's best)
  policy: learned                   # learned by off-policy IRL (Algorithms 3.2, 3.3); `model` = LQR on the known model
  position:
    Q: [10.0, 10.0, 10.0]           # choice (E7): ~1.8 rad/s closed loop, error < 5 cm by 4 s from the paper's start
    R: [1.0, 1.0, 1.0]              # R_p = I3 (Section 4)
    alpha: 0.1                      # 1/s, choice (E7): small, so the discount costs little margin (docs/paper-notes.md §6)
  attitude:
    Q: [100.0, 100.0, 100.0]        # choice (E7): ~20 rad/s roll/pitch, ~33 rad/s yaw, well above the position loop
    R: [1.0, 1.0, 1.0]              # R_Theta = I3 (Section 4)
    alpha: 0.1                      # 1/s, choice (E7)
  compensation:
    k_sigma_position: 0.1           # k_sigma1 (Section 4)
    k_sigma_attitude: 0.1           # k_sigma2 (Section 4)
    u_hat0_position: 0.1            # u_hat_Delta_p(0) (Section 4)
    u_hat0_attitude: 0.1            # u_hat_Delta_Theta(0) (Section 4)
    sigma_rate: 1.0                 # sigma_1 = sigma_2 = exp(-t) (Section 4)
    practical:                      # ftc_practical only (E12; not in the paper): see README, "Reproducing the paper"
      estimator: signed             # u = u* + u_hat, d(u_hat)/dt = k (R u* - leak u_hat), per input channel
      k_sigma_position: 1.0
      k_sigma_attitude: 20.0
      leak: 1.0e-4
      u_hat_max_position: 50.0
      u_hat_max_attitude: 50.0
  gravity: feedforward              # E11 choice: hover thrust fed forward, outside the compensated term
  attitude_reference: exact         # E13: exact inversion of (5); `paper` is (17) as printed
  yaw_reference: 0.0                # rad

learning:
  interval: 0.05                    # Delta t of (16)/(24), s (Section 4)

faults:                             # Section 4: rho_11 = 0.1, rho_22 = 0.3, rho_34 = 0.1 from t_s = 4 s
  - {quad: 1, rotor: 1, effectiveness: 0.1, time: 4.0}
  - {quad: 2, rotor: 2, effectiveness: 0.3, time: 4.0}
  - {quad: 3, rotor: 4, effectiveness: 0.1, time: 4.0}

network:                            # the team's radio (docs/network.md); no section: perfect links, as in the paper
  rate: 50.0                        # Hz, each sender broadcasts its observer state (and the leader its state)
  latency: 0.02                     # s, fixed
  jitter: 0.005                     # s, latency + U(-jitter, +jitter), seeded
  loss: {model: bernoulli, probability: 0.1}   # 10 % of the messages lost, independently
