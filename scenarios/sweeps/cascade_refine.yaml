# Stage 2 of the gain search of examples/cascade.py on the F450 (docs/cascade.md): stage 1 (cascade_search.yaml) was best at
# its fastest outer loop, so this goes past it: 3 outer-loop x 2 inner-loop bandwidths, 6 points.
# `quadsim sweep scenarios/sweeps/cascade_refine.yaml --workers 1` (from the repository's root, where `examples` imports).
base: realistic_triangle
set:
  - controller.name=examples.cascade:Cascade
  - controller.params.profile=f450
axes:
  - zip:
      - {path: controller.params.kp_pos, values: [3.0, 3.5, 4.0]}     # 1/s
      - {path: controller.params.kp_vel, values: [6.0, 7.0, 8.0]}     # 1/s
      - {path: controller.params.ki_vel, values: [4.0, 5.0, 6.0]}     # 1/s^2
  - zip:
      - {path: controller.params.kp_att, values: [8.0, 10.0]}   # 1/s
      - {path: controller.params.kp_rate, values: [25.0, 40.0]}  # 1/s
      - {path: controller.params.ki_rate, values: [12.0, 20.0]}   # 1/s^2
