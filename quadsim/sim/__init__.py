"""Simulation: airframe, team, faults, leader, graph, plants, the closed loop, one run end to end."""
