"""The wheel must carry the MJCF models and scenarios: users install it, not the repo."""

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_wheel_ships_models_and_scenarios(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--verbose", "-w", str(tmp_path), str(ROOT)],
        capture_output=True, text=True, timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    # the build's own warnings (pip shows them with --verbose): none about the package layout
    assert "would be ignored" not in proc.stdout + proc.stderr
    assert "BuildBackendWarning" not in proc.stdout + proc.stderr
    (wheel,) = tmp_path.glob("mjfault-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for model in sorted((ROOT / "models").glob("*/*.xml")):
        assert f"mjfault/models/{model.parent.name}/{model.name}" in names
    for scenario in sorted((ROOT / "mjfault" / "scenarios").glob("*.toml")):
        assert f"mjfault/scenarios/{scenario.name}" in names
    assert "mjfault/models/flexible_link/flexible_link.xml" in names
    # every module of the source tree (a subpackage missing from pyproject's list would not be)
    missing = [str(m.relative_to(ROOT)) for m in sorted((ROOT / "mjfault").rglob("*.py"))
               if str(m.relative_to(ROOT)) not in names]
    assert missing == []
    assert any(n.endswith("entry_points.txt") for n in names)


def test_models_resolve_from_the_package():
    from mjfault.models import model_path

    assert model_path("flexible_link").name == "flexible_link.xml"
    with pytest.raises(FileNotFoundError, match="no model file"):
        model_path("no_such_plant")
