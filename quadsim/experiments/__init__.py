"""Experiments made of many runs: compare, envelope."""
