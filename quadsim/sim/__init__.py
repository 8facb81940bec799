"""Simulation: airframe, team, faults, leader, graph, plants, effects, the closed loop and its log."""
