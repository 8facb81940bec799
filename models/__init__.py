"""MJCF models shipped with quadsim (package data ``quadsim.models``): one folder per airframe, and the arena."""
