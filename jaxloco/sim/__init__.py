"""Simulation: the robot description type, the MJX robot env base, terrain, domain randomisation."""
