"""Experiments made of many runs: compare, envelope, validate, sweep, and the warm-up flights; the engine they fly on (``engine.py``)."""
