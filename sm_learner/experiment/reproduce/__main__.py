"""``python -m sm_learner.experiment.reproduce``: the same as ``sm-reproduce``."""
from . import main

raise SystemExit(main())
