"""Thesis experiments that combine a task with controllers (one module per task).

They sit beside :mod:`promp_gym.evaluation` in the dependency order (``core`` <- ``control`` <-
``policy`` <- ``experiments``, ``evaluation``, ``cli``): a task folder never imports a
controller, so an experiment that executes primitives on a task lives here, and both its
benchmark script and ``promp-gym plot`` use it.

* :mod:`promp_gym.experiments.hockey` -- Fig. 2.12 and Table 2.4 (Sec. 2.5.5) on Hockey-v0.
"""
