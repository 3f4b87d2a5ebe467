"""The policies shipped in assets/policies/ (product assets): each loads and acts through robo_asym.Policy in a
process without MuJoCo, and has a model card whose figures cover every shipped split."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

POLICY_DIR = Path(__file__).resolve().parents[2] / "assets" / "policies"
SHIPPED = sorted(POLICY_DIR.glob("*.pt"))

ACT = """
import sys
sys.modules["mujoco"] = None  # any import of MuJoCo now fails
import numpy as np
from robo_asym import Policy
p = Policy.load(sys.argv[1])
rng = np.random.default_rng(0)
size = p.meta.image_size
for t in range(5):
    a = p.act(rng.integers(0, 256, (size, size, 3), dtype=np.uint8), rng.normal(size=10).astype(np.float32),
              rng.normal(size=3).astype(np.float32))
    assert a.shape == (4,) and np.all(np.isfinite(a)) and np.all(np.abs(a) <= 1.0), a
print("ok", "mujoco" in sys.modules and sys.modules["mujoco"] is not None)
"""


def test_some_policy_is_shipped():
    assert SHIPPED, f"no exported policy under {POLICY_DIR}"


@pytest.mark.parametrize("policy", SHIPPED, ids=lambda p: p.stem)
def test_shipped_policy_acts_without_mujoco_and_has_a_card(policy):
    assert policy.stat().st_size < 10 * 2**20  # a few MB: it lives in git
    out = subprocess.run([sys.executable, "-c", ACT, str(policy)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["ok", "False"]
    card = json.loads(policy.with_suffix(".json").read_text())
    assert card["policy"] == policy.name and card["episodes"] >= 100
    assert set(card["results"]) >= {"none", "train", "val", "heldout", "heldout-photo"}
    text = policy.with_suffix(".md").read_text()
    for split, r in card["results"].items():
        assert f"| {split} | {r['success_rate']:.2f} |" in text
