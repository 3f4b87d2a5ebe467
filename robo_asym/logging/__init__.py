"""Metric sinks. The training loop logs through :class:`Logger`; the algorithm never imports a sink."""

from robo_asym.logging.sinks import JsonlSink, Logger, MultiSink, ProgressLine, TensorBoardSink, make_logger

__all__ = ["JsonlSink", "Logger", "MultiSink", "ProgressLine", "TensorBoardSink", "make_logger"]
