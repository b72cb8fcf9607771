"""A newcomer's first command on the real robot: ``omnical calibrate SESSION`` with no flags.

Every shared OptiOdom session calibrates with exit code 0 (model and back end chosen from the
data, marker offset on for mocap, noise levels from the residuals), and the no-flag calibration
of the reference split's two calibration sessions dead-reckons its 12 test runs with a mean
final position error of at most 0.065 m through ``omnical evaluate``.
"""

from __future__ import annotations

import json

import pytest
import yaml

from calib.cli.main import main

SESSIONS = ("circular/221220201643", "circular/221220201701", "circular/221220201716",
            "square/221220201934", "joystick/221220202228")
TRAIN = ("square/221220201934", "circular/221220201701")
TEST = ("joystick/221220202228", "circular/221220201643", "circular/221220201716")


@pytest.mark.parametrize("session", SESSIONS)
def test_no_flag_calibration_of_every_session_exits_0(optiodom_dir, session, tmp_path, capsys):
    out = tmp_path / "cal.yaml"
    code = main(["calibrate", str(optiodom_dir / session), "-o", str(out), "--quiet"])
    assert code == 0, capsys.readouterr().err
    cal = yaml.safe_load(out.read_text())
    fit = cal["fit"]
    assert fit["converged"] and fit["identifiable"]
    sel = fit["model_selection"]
    assert sel["requested"] == "auto" and sel["chosen"] == cal["model"]
    # Mocap ground truth: the shared model carries the marker offset, per-wheel never does.
    assert cal["mocap_extrinsic"]["estimated"] is (cal["model"] == "shared")
    assert cal["noise"]["estimated"] is True
    # The real robot's errors are correlated in time: the auto estimator says which it took.
    est = fit["estimator_selection"]
    assert est["requested"] == "auto" and est["chosen"] == fit["estimator"]


def test_no_flag_calibration_of_the_reference_split(optiodom_dir, tmp_path, capsys):
    cal = tmp_path / "omni3.yaml"
    code = main(["calibrate", *[str(optiodom_dir / s) for s in TRAIN], "-o", str(cal),
                 "--quiet"])
    assert code == 0, capsys.readouterr().err
    capsys.readouterr()
    code = main(["evaluate", *[str(optiodom_dir / s) for s in TEST], "--robot", str(cal),
                 "--json"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)["calibrated"]["summary"]
    assert summary["runs"] == 12
    assert summary["mean_final_position_m"] <= 0.065, summary
