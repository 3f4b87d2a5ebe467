"""Load a script under eval/ (benchmarks, not a package) as a module, for the tests that call its functions."""

import importlib.util
from pathlib import Path
from types import ModuleType

EVAL_DIR = Path(__file__).resolve().parents[1] / "eval"


def load_eval_script(name: str) -> ModuleType:
    """``eval/<name>.py``, freshly executed."""
    spec = importlib.util.spec_from_file_location(name, EVAL_DIR / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def few_update_module(out: Path, *extra: str, size: int = 32) -> Path:
    """A perception module from a few-update probe with the gripper read-out (push, ``size`` px, the debug
    preset's encoder size): a poor reader, far from the true block. Written to ``out``/encoder.pt."""
    load_eval_script("perception_probe").main([
        "--task", "push", "--image-size", str(size), "--frames", "12", "--test-frames", "6", "--updates", "3",
        "--batch", "4", "--test-splits", "train", "--torch-threads", "1", "--encoder-channels", "8",
        "--feature-dim", "16", "--readout", "mlp+gripper", "--json", str(out / "probe.json"),
        "--save-encoder", str(out / "encoder.pt"), *extra])
    return out / "encoder.pt"


def changed_module(module: Path, out: Path) -> Path:
    """``module`` (an encoder file with its read-out) written to ``out`` with its read-out's mean moved by 1 cm:
    another file, of the same shape."""
    import torch

    saved = torch.load(module, weights_only=True)
    saved["readout"]["mean"] = [m + 0.01 for m in saved["readout"]["mean"]]
    torch.save(saved, out)
    return out
