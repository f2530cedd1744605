"""Smoke test of scripts/bench_box_pushing.py --quick (issue 4, acceptance 2-5), and the slow full run."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SCRIPT = os.path.join(ROOT, "scripts", "bench_box_pushing.py")
CONDITIONS = {"box_2m", "box_3m", "uniform", "no_box"}
CHECKS = {"2_success_demonstrated_positions", "2_success_uniform", "2_in_band", "3_force_in_band", "3_force_error_N",
          "4_via_point_success", "4_correction_fraction"}


def _run(tmp_path, *extra, timeout=600):
    out = tmp_path / "bench.json"
    proc = subprocess.run([sys.executable, SCRIPT, "--json", str(out), *extra], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(out.read_text()), proc.stdout


def test_quick_run_writes_every_part(tmp_path):
    data, printed = _run(tmp_path, "--quick")
    assert data["settings"]["quick"] and data["settings"]["episodes"] == 5
    for policy in ("mixture", "single"):
        assert set(data[policy]) == CONDITIONS
        for row in data[policy].values():
            assert row["episodes"] == 5 and 0 <= row["success_rate"] <= 1
            assert 0 <= row["in_band_both"] <= row["in_band"] <= 1
            assert 0 <= row["correction_fraction"] <= 1 and 0 <= row["demonstrator_in_band"]["in_band"] <= 1
    assert sum(data["mixture"]["uniform"]["selected_at_end"].values()) == 5
    for key in ("heavy_box", "heavy_box_tracking"):
        heavy = data[key]
        assert 0 <= heavy["force_in_band"] <= 1 and heavy["box_displacement_max"] < 1e-3   # the heavy box never moves
        for target in heavy["conditioned"]["targets"].values():
            assert np.isfinite(target["mean_measured"])
            assert target["model_force_after"] == pytest.approx(target["target"], abs=0.5)   # the conditioned ProMP
    assert "push_force" not in data["heavy_box_tracking"]["demonstrator_kwargs"]
    assert data["heavy_box"]["demonstrator_kwargs"]["push_force"] > 0
    for key in ("quad_link", "quad_link_wide"):
        q = data[key]
        assert q["episodes"] == 5 and 0 <= q["promp_samples_meeting_via_points"] <= 1 and q["tolerance"] == 0.05
    assert set(data["acceptance"]) == CHECKS | {"5_single_vs_mixture_success"}
    assert all(isinstance(data["acceptance"][k]["met"], bool) for k in CHECKS)
    assert "MISSED" in printed or "met" in printed


@pytest.mark.slow
def test_full_run_acceptance_2_to_5(tmp_path):
    """The full benchmark (100 episodes per condition, about 80 s).

    Measured (demonstration seed 0): mixture success 100% / 97% / 100% at 2 m / 3 m / uniform,
    end-effector in band >= 90.4%; heavy-box force in band 96.3%, conditioned forces -4.09 N for
    -5 N and -15.44 N for -15 N (within 1 N, the first narrowly); via-points 98% with the
    correction dominant 3.1% of the time.
    """
    data, _ = _run(tmp_path, timeout=3600)
    acc = data["acceptance"]
    for key in ("2_success_demonstrated_positions", "2_success_uniform", "2_in_band", "3_force_in_band",
                "3_force_error_N", "4_via_point_success", "4_correction_fraction"):
        assert acc[key]["met"], (key, acc[key])
    # acceptance 5: the mixture is at least as good as one primitive on all demonstrations
    for c in ("box_2m", "box_3m", "uniform"):
        assert data["mixture"][c]["success_rate"] >= data["single"][c]["success_rate"]
        assert data["mixture"][c]["in_band"] >= data["single"][c]["in_band"]
