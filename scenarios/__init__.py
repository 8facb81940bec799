"""Scenarios shipped with quadsim (package data ``quadsim.scenarios``): ``quadsim run <name>`` finds them by name."""
