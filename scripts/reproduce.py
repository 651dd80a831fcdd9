#!/usr/bin/env python3
"""Reproduce the paper's grid of runs: worlds x MTM/MM/MMT x trials, batched (see sm_learner.sweep)."""
from sm_learner.sweep import main

if __name__ == "__main__":
    raise SystemExit(main())
