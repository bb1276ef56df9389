"""train/ and its tests pass the project's ruff configuration."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_train_code_is_ruff_clean():
    ruff = Path(sys.executable).with_name("ruff")
    files = ["train", *sorted(str(p.relative_to(ROOT)) for p in (ROOT / "tests").glob("test_train_*.py"))]
    res = subprocess.run([str(ruff), "check", *files], cwd=ROOT, capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr
