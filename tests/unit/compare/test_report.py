"""compare.report and compare.figures; `locbench compare` end to end on bags it has not seen."""

from __future__ import annotations

import json
import shutil

import pytest
import yaml

from compare.cli.main import main
from compare.log import crop_log
from compare.open_log import open_log
from compare.report.comparison import write_comparison
from compare.report.markdown import markdown_table
from compare.report.results import check_results_entry
from compare.studies.compare_logs import run_comparison

PNG = b"\x89PNG\r\n\x1a\n"


#: the tests of the module fixture `comparison`: one worker computes it
COMPARISON = pytest.mark.xdist_group("report_comparison")


@pytest.fixture(scope="module")
def comparison():
    log = crop_log(open_log("sim:0"), 45.0)
    return run_comparison([log], ["ekf", "dead-reckoning"], ["nominal", "e1_map_only"], "both")


@pytest.mark.slow
@COMPARISON
def test_write_comparison(comparison, tmp_path):
    written = write_comparison(comparison, tmp_path)
    doc = json.loads((tmp_path / "results.json").read_text())
    # 2 scenarios x (ekf with calibration on and off, dead reckoning once: it cannot calibrate)
    assert len(doc["runs"]) == 2 * (2 + 1)
    assert [(e["estimator"], e["calibration"]) for e in doc["runs"][:3]] == [
        ("ekf", True), ("ekf", False), ("dead-reckoning", False)]
    for e in doc["runs"]:
        check_results_entry(e)
    assert doc["metadata"]["versions"]["numpy"]
    assert "gtsam" in doc["metadata"]["versions"] and "locbench" in doc["metadata"]["versions"]
    report = (tmp_path / "report.md").read_text()
    assert "| estimator | calibration | reference | initialized at [s] | pos RMSE [m]" in report
    # what "cal on" estimated, in one line, and the NIS of every run with innovations (not dead reckoning)
    assert 'Calibration on ("cal on", "on", "yes" in the tables) estimated radii+bias online (the robot' in report
    nis = [block.split("\n\n")[0].splitlines()[1:]
           for block in report.split("| estimator | calibration | source | innovations | gated |")[1:]]
    # the EKF on and off, each with gyro, encoders, map_pose and (nominal only: e1_map_only withholds it) gnss
    assert [len(rows) for rows in nis] == [1 + 2 * 4, 1 + 2 * 3]
    assert all(row.startswith("| ekf | ") for rows in nis for row in rows[1:])
    assert not any("| gnss |" in row for row in nis[1])
    assert "## Runtime" in report and "real-time factor" in report
    names = {p.name for p in written.figures}
    assert {"runtime.png"} <= names
    assert any(n.startswith("trajectories_") for n in names)
    assert any(n.startswith("calibration_") for n in names)
    assert any(n.startswith("error_boxes_") for n in names)
    for p in written.figures:
        assert p.read_bytes()[:8] == PNG and p.stat().st_size > 5000
    robot = yaml.safe_load((tmp_path / "config" / "robot.yaml").read_text())
    assert robot["geometry"]["track_width_m"] == 0.5
    assert (tmp_path / "config" / "topic_map.yaml").is_file()
    assert (tmp_path / "config" / "scenarios" / "e1_map_only.yaml").is_file()


@COMPARISON
def test_the_errors_figure_drops_its_yaw_panel_when_the_reference_has_no_heading(comparison, tmp_path):
    import dataclasses

    from matplotlib.image import imread

    from compare.report.figures import plot_error_boxes, plot_errors_vs_time

    group = comparison.groups[0]
    no_heading = [dataclasses.replace(c, errors={k: dataclasses.replace(e, yaw_deg=None) for k, e in c.errors.items()})
                  for c in group.cases]
    both = imread(plot_errors_vs_time(group, tmp_path / "both.png"))
    position_only = imread(plot_errors_vs_time(group, tmp_path / "position.png", cases=no_heading))
    # two panels stacked (9 x 6.5 in) against one (9 x 3.6 in)
    assert both.shape[0] / both.shape[1] > 0.6 and position_only.shape[0] / position_only.shape[1] < 0.5
    boxes = imread(plot_error_boxes({"nominal": group.cases}, tmp_path / "boxes.png"))
    boxes_position_only = imread(plot_error_boxes({"nominal": no_heading}, tmp_path / "boxes_position.png"))
    assert boxes.shape[0] / boxes.shape[1] > 0.6 and boxes_position_only.shape[0] / boxes_position_only.shape[1] < 0.5


def test_a_log_axis_is_labelled_in_plain_numbers():
    import matplotlib.pyplot as plt

    from compare.report.figures import _plain_log_y

    fig, (narrow, wide) = plt.subplots(2)
    narrow.plot([0, 1], [0.003, 0.05])
    wide.plot([0, 1], [0.01, 150.0])
    _plain_log_y(narrow)
    _plain_log_y(wide)
    fig.canvas.draw()
    labels = [[t.get_text() for t in ax.get_yticklabels() if lo <= t.get_position()[1] <= hi]
              for ax, (lo, hi) in ((narrow, (0.003, 0.05)), (wide, (0.01, 150.0)))]
    plt.close(fig)
    assert labels == [["0.005", "0.01", "0.02", "0.05"], ["0.01", "0.1", "1", "10", "100"]]


def test_the_calibration_groups_sentence():
    from compare.report.markdown import calibration_groups_sentence

    own = calibration_groups_sentence(("radii", "track"), ("radii", "track"))
    assert "estimated radii+track online (the robot config's estimator.calibrate, or --calibrate)" in own
    none = calibration_groups_sentence(("radii", "bias"), ())
    assert "estimated radii+bias online, the paper's groups: the robot config calibrates nothing" in none
    assert "fixed nominal value" in none


def test_the_sliding_window_section_says_what_cal_on_estimated():
    from compare.report.windows import sliding_markdown
    from compare.studies.windows import SlidingWindows, WindowSpec

    text = "\n".join(sliding_markdown(SlidingWindows(WindowSpec(), ("radii", "bias"), (), (), ())))
    assert "estimated radii+bias online, the paper's groups: the robot config calibrates nothing" in text


def test_markdown_table():
    assert markdown_table(["a", "b"], [[1, "x|y"]]).splitlines() == ["| a | b |", "| --- | --- |", "| 1 | x/y |"]
    # a '|' in a header would split it into two columns: escaped
    assert markdown_table(["max |e|", "b"], []).splitlines()[0] == "| max \\|e\\| | b |"


@pytest.mark.slow
def test_compare_cli_on_unseen_bag_with_its_own_topic_map(tmp_path, capsys):
    from compare.sim.bags import write_simulated_bags

    (w,) = write_simulated_bags(tmp_path / "bags", seed=5, runs=("mapping",))
    # a topic map of its own (receive stamps instead of header stamps), written next to the bag
    from compare.io.config import builtin_config

    tmap = yaml.safe_load(builtin_config("sources", "yape.yaml").read_text())
    tmap["stamp"] = "receive"
    tmap_path = tmp_path / "my_topics.yaml"
    tmap_path.write_text(yaml.safe_dump(tmap))
    bag = tmp_path / "unseen_robot_run"
    shutil.copytree(w.bag.resolve(), bag)  # the bag itself, not the output set's relative link to it
    out = tmp_path / "out"
    rc = main(["compare", str(bag), "--estimators", "ekf", "--scenario", "e1_map_only",
               "--topics", str(tmap_path), "-o", str(out), "--no-figures", "-q"])
    assert rc == 0, capsys.readouterr()
    doc = json.loads((out / "results.json").read_text())
    assert len(doc["runs"]) == 2
    for e in doc["runs"]:
        check_results_entry(e)
        assert e["log"] == str(bag) and e["scenario"] == "e1_map_only"
        # no .tum beside the renamed bag: scored against the withheld GNSS fixes (the paper's protocol)
        assert e["metrics"]["reference"] == "source:gnss"
        assert e["metrics"]["position_rmse_m"] < 1.0
    assert (out / "report.md").is_file() and (out / "config" / "topic_map.yaml").is_file()
