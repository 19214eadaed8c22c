"""`locbench run`: outputs, outage options and errors."""

import numpy as np
import pytest

from compare.cli.main import main
from compare.io.tum import read_tum
from compare.scenarios.scenario import OutageSpec
from fusion import ConfigError


def test_run_writes_tum_and_csv_and_honours_outage(tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["run", "sim:1:mapping", "--estimator", "ekf", "--calibrate", "none", "--quiet",
                 "--outage", "gnss:40:80", "--outage", "map_pose:40:80", "-o", str(out)])
    assert code == 0
    printed = capsys.readouterr().out
    assert "outage 40-80 s" in printed
    trajectory = read_tum(out / "ekf.tum")
    table = np.loadtxt(out / "ekf.csv", delimiter=",", skiprows=1)
    header = (out / "ekf.csv").read_text().splitlines()[0].split(",")
    assert header[:9] == ["t", "X", "Y", "psi", "wR", "wL", "RR", "RL", "b"] and header[9] == "var_X"
    assert table.shape == (len(trajectory), 17)
    assert np.allclose(table[:, 6:8], 0.125)  # --calibrate none: radii stay nominal
    assert np.all(table[:, 9:] > 0)


@pytest.mark.parametrize("text", ["gnss:10", "gnss:a:b", "gnss:20:10", "gnss:-1:5"])
def test_bad_outage_option(text):
    with pytest.raises(ConfigError, match="--outage"):
        OutageSpec.parse(text)


def test_bad_outage_option_exit_code(tmp_path, capsys):
    assert main(["run", "sim", "--outage", "gnss:oops", "-o", str(tmp_path)]) == 2
    assert "--outage" in capsys.readouterr().err


def test_unknown_outage_source_is_a_clear_error(tmp_path, capsys):
    assert main(["run", "sim:0:mapping", "--quiet", "--outage", "lidar:1:2", "-o", str(tmp_path)]) == 2
    assert "lidar" in capsys.readouterr().err
