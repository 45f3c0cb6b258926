"""ruff over the whole repository, as part of the tests."""

import shutil
import subprocess
from pathlib import Path

import pytest

pytestmark = pytest.mark.quick  # the whole file is in the quick tier

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.skipif(shutil.which("ruff") is None, reason="ruff is not installed")
def test_ruff_is_clean():
    result = subprocess.run(["ruff", "check", str(REPO)], capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
