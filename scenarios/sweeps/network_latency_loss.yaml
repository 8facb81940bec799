# The divergence map of the paper scenario over its radio: latency against message loss, for both ways of
# using a stale message (docs/network.md). `quadsim sweep network_latency_loss` (5 × 4 × 2 = 40 points of 20 s).
# With `predict` the constant-velocity leader is extrapolated exactly; with `hold` the bias grows with the age.
base: network_lossy                 # the paper scenario, realloc, 50 Hz messages, ±5 ms jitter
axes:
  - path: network.latency           # s
    values: [0.0, 0.02, 0.05, 0.1, 0.2]
  - path: network.loss.probability
    values: [0.0, 0.1, 0.3, 0.6]
  - path: observer.stale
    values: [predict, hold]
