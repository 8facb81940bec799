# When the fault strikes against how bad it is: quadrotor 1, rotor 1 under the re-allocating controller (realloc).
# `quadsim sweep fault_time_map` (30 points of 20 s; the policies are learned once, then cached).
# The fault time moves the fault from the transient of the formation's assembly (t < 4 s) into steady flight.
base: paper_triangle                # a shipped scenario, or a path relative to this file
set:
  - controller.name=realloc
  - "faults=[{quad: 1, rotor: 1, effectiveness: 1.0, time: 4.0}]"
axes:
  - path: faults.1.time             # s; the post-fault RMS window [t_s + 2 s, 20 s] stays non-empty
    values: [0.5, 2.0, 4.0, 8.0, 12.0, 16.0]
  - path: faults.1.effectiveness
    values: [0.7, 0.5, 0.3, 0.1, 0.05]
