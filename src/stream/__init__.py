"""Streaming (online) use of a trained encoder: its TorchScript / ONNX step modules
(step_export.py), the online anomaly monitor (monitor.py) and the work of
`python -m src.monitor` (replay.py). The exact stateful encoder itself is
src.models.streaming.StreamingEncoder (`TSRep.from_run(run).stream(window)`)."""
