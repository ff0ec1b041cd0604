"""Evolutionary training of the controllers with DEAP (the paper's protocol)."""
