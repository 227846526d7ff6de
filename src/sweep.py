"""`python -m src.sweep <the overrides of a multirun> [hydra.sweep.dir=<folder>]`: list the
jobs of a multirun and whether each is finished; runs nothing (src/experiments/sweep.py)."""

from src.experiments.sweep import main

if __name__ == "__main__":
    main()
