"""The real board's example in Python (examples/permatracks-41/track_in_python.py) is the CLI's
worked example (docs/calibration.md) to the bit: the same calibration file, the same poses."""
import csv
import subprocess
import sys

import numpy as np

from conftest import CONFIGS, ROOT

EXAMPLE = ROOT / "examples" / "permatracks-41"


def test_the_python_example_is_the_clis_worked_example(magtrack_bin, tmp_path):
    cli = tmp_path / "cli"
    subprocess.run([sys.executable, EXAMPLE / "prepare.py", cli], check=True, capture_output=True)
    subprocess.run([magtrack_bin, "calibrate", "rig", "--config", CONFIGS / "permatracks-41.toml",
                    "--measurements", "calibration.csv", "--averaged", "1", "--estimate",
                    "sensor_field,strength,magnet_offset,board_height,direction,scale,row_field",
                    "--learn-noise", "--sweeps", "216 s,432 s", "--out", "calibration.toml"],
                   check=True, capture_output=True, cwd=cli)
    subprocess.run([magtrack_bin, "track", "--config", "calibrated.toml", "--samples", "samples.csv",
                    "--out", "poses.csv"], check=True, capture_output=True, cwd=cli)
    python = tmp_path / "python"
    run = subprocess.run([sys.executable, EXAMPLE / "track_in_python.py", python],
                         check=True, capture_output=True, text=True)
    assert (python / "calibration.toml").read_text() == (cli / "calibration.toml").read_text()
    poses = np.load(python / "poses.npz")
    with open(cli / "poses.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(poses["x"]) == 162
    for column in ["x", "y", "z", "hx", "hy", "hz", "sigma_x", "cost"]:
        assert [float(r[column]) for r in rows] == poses[column].tolist(), column
    assert "21 cm      27     100.0%" in run.stdout
    assert (python / "error_per_height.png").stat().st_size > 10_000
