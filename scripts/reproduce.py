#!/usr/bin/env python3
"""Reproduce the paper's grid of runs: worlds x MTM/MM/MMT x trials, batched (see sm_learner.experiment.reproduce)."""
from sm_learner.experiment.reproduce import main

if __name__ == "__main__":
    raise SystemExit(main())
