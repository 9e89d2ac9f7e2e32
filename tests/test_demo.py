"""`make demo` is the first thing a newcomer runs: it must produce every promised file."""

import pytest

from mjfault import demo

pytestmark = pytest.mark.slow


def test_demo_writes_recordings_arrays_metrics_plots_and_prints_the_table(tmp_path, capsys):
    assert demo.main(["--out", str(tmp_path)]) == 0
    for scenario in demo.DEMO_SCENARIOS:
        for plant in ("mujoco", "nominal"):
            for ext in ("rrd", "npz", "json"):
                assert (tmp_path / f"{scenario}.{plant}.{ext}").stat().st_size > 0
            assert (tmp_path / "plots" / f"{scenario}.{plant}.faults.png").is_file()
    out = capsys.readouterr().out
    table = out[out.index("headline metrics"):].splitlines()
    assert table[1].split()[:3] == ["scenario", "[plant]", "smo/fa"]
    assert any(line.startswith("flexible-link-paper [nominal]") for line in table)
