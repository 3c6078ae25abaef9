"""One-process experiments on the in-process trial, each run as `python -m sim_world.experiments.NAME`."""
