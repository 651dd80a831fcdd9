"""Ways to run an experiment, side by side: the launcher (the live graph), replay (bags into the
trainer, offline) and reproduce (the paper's grid of trials). The only place that joins worlds
(sm_sim) and the method (sm_learner's core)."""
