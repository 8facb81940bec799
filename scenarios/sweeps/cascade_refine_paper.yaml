# Stage 2 of the gain search of examples/cascade.py on the paper airframe in MuJoCo (docs/cascade.md): stage 1
# (cascade_search_paper.yaml) was best at its fastest corner, so this goes past it: 2 outer x 3 inner bandwidths, 6 points.
# `quadsim sweep scenarios/sweeps/cascade_refine_paper.yaml --workers 1` (from the repository's root, where `examples` imports).
base: paper_triangle
set:
  - plant=mujoco
  - controller.name=examples.cascade:Cascade
  - controller.params.profile=paper_quad
axes:
  - zip:
      - {path: controller.params.kp_pos, values: [3.0, 4.0]}     # 1/s
      - {path: controller.params.kp_vel, values: [6.0, 8.0]}     # 1/s
      - {path: controller.params.ki_vel, values: [4.0, 6.0]}     # 1/s^2
  - zip:
      - {path: controller.params.kp_att, values: [20.0, 25.0, 30.0]}   # 1/s
      - {path: controller.params.kp_rate, values: [160.0, 200.0, 250.0]}  # 1/s
      - {path: controller.params.ki_rate, values: [1200.0, 2000.0, 3000.0]}   # 1/s^2
