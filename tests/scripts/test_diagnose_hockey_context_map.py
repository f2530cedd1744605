"""scripts/diagnose_hockey_context_map.py (issue 5, acceptance 3 diagnosis): arguments, and the finding
behind (f)'s default context vector on demonstration seed 0."""
import json
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SCRIPT = os.path.join(ROOT, "scripts", "diagnose_hockey_context_map.py")


@pytest.mark.parametrize("args, name", [(["--n-grid", "1"], "--n-grid"), (["--seeds", "-1"], "--seeds")])
def test_rejects_bad_arguments(tmp_path, args, name):
    proc = subprocess.run([sys.executable, SCRIPT, "--json", str(tmp_path / "x.json"), *args],
                          capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode != 0 and name in proc.stderr


def test_the_quadratic_context_keeps_the_strikes_speed(tmp_path):
    """On seed 0's angle set the linear map's conditioned means swing 0.095 m/s faster at the ends of the
    demonstrated range than in its middle (the teacher swings at one speed); with ``[a, a^2]`` 0.032 m/s
    (measured).  Asserted: the quadratic range is below half the linear one, and both maps aim at the
    same mean speed (within 0.05 m/s, about 3 %) at the centre of the range."""
    out = tmp_path / "map.json"
    proc = subprocess.run([sys.executable, SCRIPT, "--json", str(out), "--seeds", "0"],
                          capture_output=True, text=True, timeout=300, cwd=ROOT,
                          env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert proc.returncode == 0, proc.stderr[-3000:]
    row, = json.loads(out.read_text())["rows"]
    lin, quad = row["linear"], row["quadratic"]
    assert len(lin["impact_speeds"]) == len(quad["impact_speeds"]) == len(row["angles"]) == 7
    assert quad["range"] < 0.5 * lin["range"], (quad["range"], lin["range"])
    assert abs(quad["impact_speeds"][3] - lin["impact_speeds"][3]) < 0.05
