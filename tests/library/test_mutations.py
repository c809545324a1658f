"""Integration tier: every mutation of eq. 4 and eq. 5 in tests/helpers/mutations.py is killed."""
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.integration
def test_every_mutation_of_the_equations_is_killed():
    proc = subprocess.run([sys.executable, "tests/helpers/mutations.py"], cwd=ROOT,
                          capture_output=True, text=True, timeout=3600)
    assert proc.returncode == 0, (
        f"tests/helpers/mutations.py exited with {proc.returncode}:\n"
        f"{proc.stdout}\n{proc.stderr}")
