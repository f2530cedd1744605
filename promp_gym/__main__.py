"""``python -m promp_gym ...``: the ``promp-gym`` command line (:mod:`promp_gym.cli`)."""
import sys

from .cli import main

sys.exit(main())
