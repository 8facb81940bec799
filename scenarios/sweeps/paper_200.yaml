# The 200-point acceptance sweep: the paper scenario under realloc, one rotor of quadrotor 1 failing.
# `quadsim sweep paper_200 --workers 2` (200 points of 8 s: 10 effectiveness levels × 4 rotors × 5 fault times;
# the policies are learned once, then cached). Measured figures in docs/sweeps.md.
base: paper_triangle                # a shipped scenario, or a path relative to this file
set:
  - controller.name=realloc
  - duration=8                      # s; the post-fault RMS window [t_s + 2 s, 8 s] stays non-empty for every fault time
  - "faults=[{quad: 1, rotor: 1, effectiveness: 1.0, time: 4.0}]"
axes:
  - path: faults.1.effectiveness
    values: [1.0, 0.9, 0.8, 0.7, 0.6, 0.5, 0.4, 0.3, 0.2, 0.1]
  - path: faults.1.rotor
    values: [1, 2, 3, 4]
  - path: faults.1.time             # s
    values: [3.0, 3.5, 4.0, 4.5, 5.0]
