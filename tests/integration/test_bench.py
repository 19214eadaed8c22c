"""``locbench bench`` runs on a short log and writes bench.json in the documented schema (no timing asserts)."""

from __future__ import annotations

import json

import pytest

from compare.cli.main import main  # noqa: E402


@pytest.mark.slow
def test_bench_command_writes_schema(tmp_path, capsys):
    out = tmp_path / "bench"
    rc = main(["bench", "-o", str(out), "--duration", "10", "--repeats", "1", "--batch-duration", "1",
               "--estimators", "ekf,ekf-online,filterpy-ekf,smoother,smoother-every6,smoother-batch,dead-reckoning"])
    assert rc == 0
    data = json.loads((out / "bench.json").read_text())
    assert (out / "bench.txt").read_text().strip()
    estimators = data["estimators"]
    for name in ("ekf", "ekf-online", "filterpy-ekf", "smoother", "smoother-every6", "smoother-batch",
                 "dead-reckoning"):
        entry = estimators[name]
        assert entry["name"] == name
        assert set(entry["step_time_us"]) >= {"mean", "p50", "p99", "max"}
        assert entry["step_time_us"]["mean"] > 0
        assert entry["realtime_factor"] > 0
        assert entry["what"]
    for name in ("ekf-online", "filterpy-ekf", "smoother"):
        assert all(estimators[name]["step_time_us"][k] > 0 for k in ("p50", "p99", "max"))
    assert data["ratios"]["ekf_vs_filterpy"] > 0
    assert 0 <= estimators["smoother"]["callbacks"]["callback_share"] <= 1
    assert estimators["smoother-batch"]["cropped_s"] == 1
    assert data["duration_s"] == pytest.approx(10, abs=0.1)
    assert "ekf_vs_filterpy" in capsys.readouterr().out


def test_unknown_configuration_is_a_clean_error(capsys):
    with pytest.raises(SystemExit) as info:
        main(["bench", "--estimators", "nope"])
    assert info.value.code == 2
    assert "invalid choice: 'nope'" in capsys.readouterr().err
