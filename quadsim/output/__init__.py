"""Everything that reads a log: metrics, figures, rendering, video; and all-or-nothing file writes."""
