#!/usr/bin/env python3
"""Start the sensorimotor graph (same as the sm-launch console script)."""
from sm_learner.experiment.launch import main

if __name__ == "__main__":
    raise SystemExit(main())
