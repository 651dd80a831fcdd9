#!/usr/bin/env python3
"""Train the learner offline on recorded MCAP bags (same as the sm-replay console script).

    python scripts/replay.py BAG [BAG ...] --out DIR --steps N [--seed S] [--dim-h D] [--members K]
                             [--eval-every E] [--resume]
"""
from sm_learner.experiment.replay import main

if __name__ == "__main__":
    raise SystemExit(main())
