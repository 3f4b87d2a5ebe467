"""Small metric sinks: JSON lines (always), TensorBoard (when installed), a console progress line."""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Protocol


class Logger(Protocol):
    def log(self, metrics: Mapping[str, Any]) -> None: ...

    def close(self) -> None: ...


class JsonlSink:
    """Appends one JSON object per log point to ``path`` (flushed every line, so a crash loses nothing)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "a", encoding="utf-8")

    def log(self, metrics: Mapping[str, Any]) -> None:
        clean = {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in metrics.items()}
        self._f.write(json.dumps(clean) + "\n")
        self._f.flush()

    def close(self) -> None:
        self._f.close()


class TensorBoardSink:
    """Scalars to TensorBoard event files; only constructed when ``torch.utils.tensorboard`` imports."""

    def __init__(self, logdir: str | Path) -> None:
        from torch.utils.tensorboard import SummaryWriter  # raises ImportError without tensorboard

        self._w = SummaryWriter(str(logdir))

    def log(self, metrics: Mapping[str, Any]) -> None:
        step = int(metrics.get("env_steps", 0))
        for k, v in metrics.items():
            if k != "env_steps" and isinstance(v, (int, float)) and not isinstance(v, bool):
                self._w.add_scalar(k, v, step)

    def close(self) -> None:
        self._w.close()


class MultiSink:
    def __init__(self, *sinks: Logger) -> None:
        self.sinks = list(sinks)

    def log(self, metrics: Mapping[str, Any]) -> None:
        for s in self.sinks:
            s.log(metrics)

    def close(self) -> None:
        for s in self.sinks:
            s.close()


def make_logger(run_dir: str | Path) -> MultiSink:
    run_dir = Path(run_dir)
    sinks: list[Logger] = [JsonlSink(run_dir / "metrics.jsonl")]
    try:
        sinks.append(TensorBoardSink(run_dir / "tb"))
    except ImportError:
        pass
    return MultiSink(*sinks)


def _clock(seconds: float) -> str:
    s = int(max(seconds, 0))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


class ProgressLine:
    """One status line: env steps, elapsed time and ETA, steps/s, recent success, losses. Rewrites itself
    on a terminal; otherwise (a log file, CI) writes one line every ``every_steps`` env steps."""

    def __init__(self, total: int, stream=sys.stderr, min_interval: float = 0.5, every_steps: int = 1000) -> None:
        self.total = total
        self.stream = stream
        self.tty = hasattr(stream, "isatty") and stream.isatty()
        self.min_interval = min_interval
        self.every_steps = max(1, every_steps)
        self._last = 0.0
        self._last_steps: int | None = None
        self._start = time.monotonic()
        self._start_steps: int | None = None

    def update(self, steps: int, fields: Mapping[str, float], force: bool = False) -> None:
        now = time.monotonic()
        if self._start_steps is None:
            self._start_steps = steps
        if not force and self.tty and now - self._last < self.min_interval:
            return
        if not force and not self.tty and self._last_steps is not None \
                and steps // self.every_steps == self._last_steps // self.every_steps:
            return
        self._last, self._last_steps = now, steps
        frac = min(1.0, steps / max(self.total, 1))
        bar = "#" * int(24 * frac) + "-" * (24 - int(24 * frac))
        elapsed = now - self._start
        done = steps - self._start_steps
        eta = _clock(elapsed / done * (self.total - steps)) if done > 0 else "?"
        text = " ".join(f"{k}={v:.3g}" for k, v in fields.items() if isinstance(v, (int, float)))
        line = f"[{bar}] {steps}/{self.total} elapsed {_clock(elapsed)} eta {eta} {text}"
        if self.tty:
            self.stream.write("\r" + line[:200].ljust(120))
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()
