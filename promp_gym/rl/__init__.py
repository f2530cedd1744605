"""Episodic weight-space RL on top of the imitation policy (thesis Sec. 5.2).

* :class:`EpisodicWeightSpace` -- a task as an env whose step is one whole episode and
  whose action is the primitive's weight vector in whitened coordinates;
* :mod:`promp_gym.rl.optimizers` -- PoWER, episodic REPS (and its contextual variant),
  CMA-ES, with one ask/tell interface;
* :func:`refine` -- the training loop (parallel rollouts, learning curve, checkpoints).
"""
from .optimizers import CMAES, ContextualREPS, EpisodicREPS, Optimizer, PoWER
from .refine import ALGORITHMS, RefineResult, refine
from .wrapper import EpisodicWeightSpace

__all__ = ["EpisodicWeightSpace", "refine", "RefineResult", "ALGORITHMS",
           "Optimizer", "PoWER", "EpisodicREPS", "ContextualREPS", "CMAES"]
