"""The odometry EKF on the real OptiOdom reference split (issue 8, "Done when", 5th bullet).

Calibrate with ``omnical calibrate --marker-offset`` on the calibration sessions, run the EKF
(encoders only, the configuration ``omnical odom`` builds from that file) on the 12 test runs
from each run's first ground-truth pose, and compare its final pose with the ground truth as
:mod:`calib.evaluate` compares dead reckoning (positions of the track against the mocap
positions at the same stamps). Skipped without the shared sample.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from calib import se2
from calib.cli.main import main
from calib.cli.odom import odometry_config
from calib.evaluate import dead_reckon_run, summarise, track_errors
from calib.io import read_logs, read_optiodom_robot
from calib.odometry import choose_noise, run_odometry
from calib.robot import Calibration

#: ``../shared/datasets/optiodom-omni3`` beside the checkout (as tests/conftest.py lays it out).
ROOT = Path(__file__).resolve().parents[1]
OPTIODOM = Path(os.environ.get("OMNICAL_SHARED", ROOT.parent / "shared")) / "datasets" / \
    "optiodom-omni3"

TRAIN = ("square/221220201934", "circular/221220201701")
TEST = ("joystick/221220202228", "circular/221220201643", "circular/221220201716")

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not OPTIODOM.is_dir(), reason=f"no OptiOdom sample at {OPTIODOM}"),
]

@pytest.fixture(scope="module")
def split(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """Calibration of the calibration sessions, the test runs and the EKF's final poses."""
    cal_path = tmp_path_factory.mktemp("odom_real") / "omni3.yaml"
    assert main(["calibrate", *[str(OPTIODOM / s) for s in TRAIN], "--marker-offset",
                 "-o", str(cal_path), "--quiet"]) == 0
    calibration = Calibration.from_yaml(cal_path)
    noise = choose_noise(calibration, None, str(cal_path))
    config = odometry_config(calibration, noise, gyro=False, consider=True)
    runs = read_logs([OPTIODOM / s for s in TEST], calibration.robot)
    nominal = read_optiodom_robot(OPTIODOM / TEST[0])
    ekf_err, nees, cal_dr, nom_dr = [], [], [], []
    for run in runs:
        t, est, truth = dead_reckon_run(run, calibration.robot)
        cal_dr.append(track_errors(run.name, t, est, truth))
        nom_dr.append(track_errors(run.name, *dead_reckon_run(run, nominal)))
        track = run_odometry(run, config, start_pose=truth[0]).track
        # the EKF's stamps are the encoder stamps; the comparison is at the last truth stamp
        k = int(np.searchsorted(track.t, t[-1]))
        assert track.t[k] == pytest.approx(t[-1], abs=1e-9)
        e = truth[-1] - track.pose[k]
        e[2] = se2.wrap_angle(e[2])
        ekf_err.append(float(np.hypot(e[0], e[1])))
        nees.append(float(e @ np.linalg.solve(track.pose_cov[k], e)))
    return {"runs": len(runs), "noise": noise, "consider": config.param_cov is not None,
            "ekf": float(np.mean(ekf_err)), "nees": float(np.mean(nees)),
            "calibrated": summarise(cal_dr)["mean_final_position_m"],
            "nominal": summarise(nom_dr)["mean_final_position_m"]}


def test_ekf_final_error_beats_nominal_and_matches_dead_reckoning(split):
    assert split["runs"] == 12
    assert split["consider"]
    print(f"EKF {split['ekf']:.4f} m, calibrated DR {split['calibrated']:.4f} m, nominal "
          f"{split['nominal']:.4f} m")
    assert split["ekf"] < split["nominal"]
    assert split["ekf"] <= 1.1 * split["calibrated"]


def test_final_pose_nees_between_1_and_9(split):
    """With the slip calibrate estimates into the noise section (measured: slip 1.23 per 1 ms,
    mean NEES 1.8; the documented default slip 0.01 gives about 10700)."""
    assert split["noise"].source == "calibration"
    print(f"mean NEES {split['nees']:.1f} (slip {split['noise'].slip_sigma:g}, "
          f"{split['noise'].source})")
    assert 1.0 <= split["nees"] <= 9.0
