"""Online anomaly monitor on a recording or a live stream of a trained run:

    python -m src.monitor run_dir=<run> input=<file.csv | file.parquet | file.npz | -> window=<steps>
                          [every=1] [threshold=<score>] [label_column=<name>] [nominal=<label>]
                          [calibrate=<nominal recording>] [rate=<Hz>] [gap=<seconds>]
                          [bad_rows=skip|error] [context=full|window]
                          [time_column=...]
                          [columns=[a,b,c]] [data_key=data] [checkpoint=last.ckpt] [threads=1]

Replays the input (input=-: CSV rows on standard input, a header line first, one sample a
line, each scored as it arrives) through the run's streaming encoder (src/models/streaming.py,
window=W: the max over the last W steps' features) and scores a window every `every`
samples with the detector stored in the run folder (anomaly_detector.npz/.json, written when
the run is scored with a nominal class: src.train with eval.after_train=true, or
src.evaluate). Prints one JSON line per alarm ({"event": "alarm", "line", "sample", "time",
"score", "low", "high", ...}) and a last summary line ({"event": "summary", "samples",
"windows_scored", "alarms", "samples_per_s", "skipped", "gaps_reset", ...}); with
label_column, the summary's "labelled" part gives the detection delay (samples and seconds)
and the false alarms per hour.

context=full (default): the window's representation is the streaming windowed max (its
features see the whole causal past; O(1) work per sample). context=window: each scored
window is encoded alone (zero left context, as the offline evaluation encodes a window:
the representation the stored detector was fit on when W is the training window length;
O(W) per scored window). They differ when the encoder's receptive field exceeds W
(docs/usage_python.md, Streaming).

Alarm rule: a score outside the stored 3-sigma bounds of the nominal train scores (as the
offline evaluation decides), or threshold=X: a score above X, or calibrate=<file>: a score
outside the 3-sigma bounds of the scores of a nominal recording streamed the same way
(window, every, context) first. The stored bounds come from whole training series encoded
alone; a stream's windows, whose features see the whole past, need not score like them
(on BorealTC the stored bounds alarm on most nominal windows: docs/performance.md), so
calibrating on a nominal stretch of the robot's own stream is the usual mode. Channels are taken by name
as src.encode takes them (the run's channel names; columns=[...] overrides); the time
column (default: the run's dataset time_column, else "time") is used when present.

Bad input: a row with another channel count is an error naming the line; a NaN, empty or
non-numeric channel cell is skipped and counted (bad_rows=error: an error); a timestamp
not after the previous one is skipped and counted; a gap of more than `gap` seconds
(default 10 periods, the period from rate= or the median of the first time steps) resets
the stream and is counted. Errors are one line starting "error:".
"""

from __future__ import annotations

import sys

from src.data.series import DataError
from src.io.commands import exit_on_help
from src.stream.replay import monitor_run, parse_args


def main(argv: list[str] | None = None) -> None:
    from src.run.load import RunError

    argv = sys.argv[1:] if argv is None else argv
    exit_on_help(argv, __doc__)
    try:
        monitor_run(parse_args(argv))
    except (DataError, RunError) as e:
        raise SystemExit(f"error: {e}") from None
    except KeyboardInterrupt:
        raise SystemExit("error: interrupted") from None


if __name__ == "__main__":
    main()
