# The paper scenario's fault envelope: quadrotor 1, rotor 1 from 1.0 down to 0.05 effectiveness, four controllers.
# `quadsim sweep paper_envelope` (44 points of 20 s; the policies are learned once, then cached).
# The same question as `quadsim envelope paper_triangle --controllers ftc,ftc_practical,nominal,realloc`,
# as a sweep: one row per point in results.parquet, the heat map and the curves in figures/.
base: paper_triangle                # a shipped scenario, or a path relative to this file
set:                                # the one swept fault replaces the paper's three (as `quadsim envelope` does)
  - "faults=[{quad: 1, rotor: 1, effectiveness: 1.0, time: 4.0}]"
axes:
  - path: faults.1.effectiveness
    values: [1.0, 0.9, 0.8, 0.7, 0.6, 0.5, 0.4, 0.3, 0.2, 0.1, 0.05]
  - path: controller.name
    values: [ftc, ftc_practical, nominal, realloc]
