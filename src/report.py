"""`python -m src.report <folder> [--paper] [--where k=v] ...`: tables of the runs of a folder or
of a campaign's records, with the seeds' spread (src/experiments/report.py; `--help` lists the
options)."""

from src.experiments.report import main

if __name__ == "__main__":
    main()
