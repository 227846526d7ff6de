"""`python -m src.records export <folder> --campaign <name> [--root <dir>]`: append the
records of a folder's finished runs to results/<campaign>/runs.jsonl (src/experiments/records.py)."""

from src.experiments.records import main

if __name__ == "__main__":
    main()
