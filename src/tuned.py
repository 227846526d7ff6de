"""The tuned comparison's command line (the library: src/experiments/tuned.py).

    python -m src.tuned plan [--dataset D] [--method M]     # each search's picks; what is left
    python -m src.tuned retrain [--dataset D] [--method M] [--dry-run]  # retrain what is not
                                                            # recorded yet (5 seeds each)
    python -m src.tuned table --dataset D [--picks]         # the markdown table (docs/results.md)

The searches themselves are ordinary searches, recorded in the `tuned_search` campaign:
    python -m src.train -m hparams_search=<method> dataset=<D> hydra.sweeper.n_trials=6 \\
        hparams.max_steps=500 hparams.pruner=null results=tuned_search
(docs/results.md "The tuned comparison" has the whole campaign's commands).
"""

from __future__ import annotations

import shlex
import subprocess
import sys

from src.experiments import tuned
from src.io.commands import python
from src.io.paths import PROJECT_ROOT


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    args = tuned.parser().parse_args(argv)
    if args.action == "table":
        rest = list(argv)
        rest.remove("table")
        print("\n".join(tuned.table_lines(rest, PROJECT_ROOT)))
        return
    root = args.results or tuned.results_root()
    campaign = tuned.load(root, args.search)
    for p in campaign.problems:
        print(f"warning: {p}", file=sys.stderr)
    picks = campaign.picks(args.dataset, args.method)
    if not picks:
        raise SystemExit(f"error: no search trials recorded in {root}/{tuned.SEARCH_CAMPAIGN}"
                         + (f" for dataset {args.dataset}" if args.dataset else "")
                         + (f" for method {args.method}" if args.method else ""))
    todo = []
    for pick, tasks in tuned.distinct_picks(picks):
        done = len(campaign.retrained(pick))
        print(f"{pick.dataset} {pick.method}: trial {pick.trial} best for {', '.join(tasks)}; "
              f"{done}/{args.seeds} seeds recorded", flush=True)
        if done < args.seeds:
            todo.append(pick)
    if args.action == "plan" or not todo:
        print(f"{len(todo)} retrains left: {python()} -m src.tuned retrain"
              + (f" --dataset {args.dataset}" if args.dataset else ""), flush=True)
        return
    for i, pick in enumerate(todo, 1):
        cmd = [sys.executable, *tuned.retrain_command(pick, args.outputs, root, args.seeds)]
        print(f"[{i}/{len(todo)}] {python()} {shlex.join(cmd[1:])}", flush=True)
        if args.dry_run:
            continue
        res = subprocess.run(cmd, cwd=PROJECT_ROOT)
        if res.returncode != 0:
            raise SystemExit(f"error: the retrain of {pick.dataset} {pick.method} trial "
                             f"{pick.trial} failed (exit {res.returncode})")


if __name__ == "__main__":
    main()
