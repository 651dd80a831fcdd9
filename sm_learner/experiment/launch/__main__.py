"""``python -m sm_learner.experiment.launch``: the same as ``sm-launch``."""
from .run import main

raise SystemExit(main())
