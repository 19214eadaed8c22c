"""What ``locbench tune`` writes: the includable noise YAML, the calibration-groups YAML, the JSON report.

Each YAML starts with comments giving the command that produced it and what
it was tuned on, so a robot config that includes it says where its numbers
come from. Files are written atomically through ``compare.io.files``.
"""

from __future__ import annotations

from pathlib import Path

import yaml

from compare.io.files import write_json, write_text
from compare.io.output_files import output_file
from compare.studies.calibration_selection import CalibrationSelection, SubsetScore
from compare.studies.tune import TuneResult, large_move_text, large_moves


def tune_yaml(result: TuneResult, command: str, log_name: str) -> str:
    """The includable ``process_noise`` and ``sources`` sections, with their provenance as comments."""
    t0, t1 = result.window_s
    header = (f"# Produced by: {command}\n"
              f"# Tuned on [{t0:g}, {t1:g}) s of {log_name}: time offsets by yaw-rate cross-correlation,\n"
              f"# noise by maximum likelihood of the EKF innovations ({result.evaluations} evaluations).\n"
              f"# Include it from a robot config that holds name, geometry and estimator: include: <this file>\n")
    for move in large_moves(result.values_before, result.values_after):
        header += f"# CHECK before including: {large_move_text(*move)}; the source's data or units may be off\n"
    return header + yaml.safe_dump(result.includable(), sort_keys=False, default_flow_style=None)


def selection_lines(selection: CalibrationSelection) -> list[str]:
    """One line per calibration subset, the best median ratio first."""
    def key(item):
        return item[1].median if item[1].median is not None else float("inf")

    lines = []
    for label, st in sorted(selection.ratios.items(), key=key):
        line = (f"{label:<18} median ratio {st.median:.2f} (quartiles {st.p25:.2f}-{st.p75:.2f})"
                if st.median is not None else f"{label:<18} no scored window")
        lines.append(line + _fold_text(selection.scores.get(label)))
    return lines


def _fold_text(score: SubsetScore | None) -> str:
    """", folds 0.80/0.90/1.00, score + spread 1.00" of a subset's fold scores (empty for None)."""
    if score is None:
        return ""
    folds = "/".join("-" if m is None else f"{m:.2f}" for m in score.fold_medians)
    rank = "-" if score.score is None or score.spread is None else f"{score.score + score.spread:.2f}"
    return f", folds {folds}, score + spread {rank}"


def selection_verdict(selection: CalibrationSelection) -> str:
    """'chose radii,track', or why nothing was chosen."""
    if selection.chosen:
        return f"chose {selection.chosen_label}"
    return f"chose none: no subset's fold score + spread beats calibration off by {100 * selection.margin:.0f} %"


def calibration_yaml(selection: CalibrationSelection, command: str, log_name: str) -> str:
    """The includable ``estimator.calibrate`` section, with the table it was chosen on as comments."""
    spec, (t0, t1) = selection.spec, selection.window_s
    header = (f"# Produced by: {command}\n"
              f"# Calibration groups chosen on {selection.windows} held-out {spec.duration_s:g} s outages of every "
              f"absolute\n# source (one every {spec.step_s:g} s) inside [{t0:g}, {t1:g}) s of {log_name}, EKF with "
              f"every\n# subset; median drift ratio to none calibrated, and per fold of the windows in time\n"
              "# (compare.studies.calibration_selection):\n"
              + "".join(f"#   {line}\n" for line in selection_lines(selection))
              + f"# {selection_verdict(selection)}.\n"
              "# Include it from the robot config (whose estimator section must not set calibration or calibrate).\n")
    return header + yaml.safe_dump({"estimator": {"calibrate": list(selection.chosen)}}, sort_keys=False,
                                   default_flow_style=None)


def _write_named(path: str | Path, text: str) -> Path:
    """One output file the user named, staged and renamed into place (a kill leaves the old file or the new)."""
    with output_file(path) as staged:
        write_text(staged, text)
    return Path(path)


def write_tune_yaml(path: str | Path, result: TuneResult, command: str, log_name: str) -> Path:
    """``tune_yaml`` put in place as a whole (a failed write leaves the previous file whole)."""
    return _write_named(path, tune_yaml(result, command, log_name))


def write_calibration_yaml(path: str | Path, selection: CalibrationSelection, command: str, log_name: str) -> Path:
    """``calibration_yaml`` put in place as a whole."""
    return _write_named(path, calibration_yaml(selection, command, log_name))


def write_tune_report(path: str | Path, result: TuneResult) -> Path:
    """The tuning report (``TuneResult.summary``) as JSON, put in place as a whole."""
    with output_file(path) as staged:
        write_json(staged, result.summary())
    return Path(path)
