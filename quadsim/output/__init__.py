"""Everything that reads a log: metrics, fault detection, figures, replay, rendering, video."""
