"""DEAP's own individuals, for the tests that hold `evolve.toolbox`'s array hall of fame to
DEAP's `tools.HallOfFame` (the toolbox itself no longer uses DEAP's creator)."""

from __future__ import annotations

from typing import Any

import numpy as np

FITNESS = "NeuroblimpFitnessMin"
INDIVIDUAL = "NeuroblimpIndividual"


def make_individual(genome: np.ndarray, fitness: float) -> Any:
    """A `creator.NeuroblimpIndividual` (numpy array, fitness minimized) with its fitness set;
    the creator classes are made once per process (creator is global)."""
    from deap import base, creator

    if not hasattr(creator, FITNESS):
        creator.create(FITNESS, base.Fitness, weights=(-1.0,))
    if not hasattr(creator, INDIVIDUAL):
        creator.create(INDIVIDUAL, np.ndarray, fitness=getattr(creator, FITNESS))
    ind = np.array(genome, dtype=np.float64).view(getattr(creator, INDIVIDUAL))
    ind.fitness = getattr(creator, FITNESS)((float(fitness),))
    return ind
