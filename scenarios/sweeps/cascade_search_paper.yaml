# The gain search of examples/cascade.py on the paper airframe in MuJoCo (docs/cascade.md): 4 outer-loop x 4 inner-loop bandwidths, 16 points.
# `quadsim sweep scenarios/sweeps/cascade_search_paper.yaml --workers 1` (from the repository's root, where `examples` imports).
# Each axis scales one loop's gains together: outer (kp_pos, kp_vel, ki_vel), inner (kp_att, kp_rate, ki_rate).
base: paper_triangle
set:
  - plant=mujoco
  - controller.name=examples.cascade:Cascade
  - controller.params.profile=paper_quad
axes:
  - zip:
      - {path: controller.params.kp_pos, values: [1.0, 1.5, 2.0, 2.5]}     # 1/s
      - {path: controller.params.kp_vel, values: [2.0, 3.0, 4.0, 5.0]}     # 1/s
      - {path: controller.params.ki_vel, values: [0.5, 1.0, 2.0, 3.0]}     # 1/s^2
  - zip:
      - {path: controller.params.kp_att, values: [8.0, 12.0, 16.0, 20.0]}   # 1/s
      - {path: controller.params.kp_rate, values: [40.0, 80.0, 120.0, 160.0]}  # 1/s
      - {path: controller.params.ki_rate, values: [100.0, 300.0, 600.0, 1200.0]}   # 1/s^2
