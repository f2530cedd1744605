"""scripts/diagnose_hockey_noise.py (the hockey demonstrator's noise sources): a small run."""
import pytest
from _script import load

diag = load("diagnose_hockey_noise")


def test_each_noise_source_spreads_its_own_quantity():
    """Three shots per source: the aim noise moves the angle and leaves the distance (below 5 mm), the
    speed noise moves the distance and leaves the angle (below 0.05 degrees)."""
    aim, speed = diag.spread("aim", 3, 70_000), diag.spread("speed", 3, 70_000)
    assert aim["angle_std_deg"] > 0.2 and aim["distance_std_m"] < 0.005
    assert speed["distance_std_m"] > 0.005 and speed["angle_std_deg"] < 0.05
    assert aim["demonstrator_kwargs"] == {"angle_noise_std": 1.0, "speed_noise_std": 0.0, "posture_noise_std": 0.0}


def test_main_rejects_too_few_shots(tmp_path):
    with pytest.raises(SystemExit):
        diag.main(["--json", str(tmp_path / "x.json"), "--shots", "1"])
    assert not (tmp_path / "x.json").exists()
