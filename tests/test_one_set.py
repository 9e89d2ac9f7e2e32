"""The kill test of issue 10: a run's three files are one set, whenever the writer dies.

50 SIGKILLs at random moments while a run is written into a folder that already holds
one (the two differ in seed): after each, the folder holds the old set or the new set,
all three files carrying one run id — never a mix — and the next run leaves no temporary
file. The kills are made by ``kill_writer.py`` in a process of its own (it forks the
writers before rerun starts any thread); this test reads every snapshot it left.
"""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from mjfault.record import read_npz, read_rrd

KILLS = 50
STEM = "flexible-link-healthy.nominal"


def test_fifty_kills_leave_one_whole_set(tmp_path):
    helper = Path(__file__).with_name("kill_writer.py")
    proc = subprocess.run([sys.executable, str(helper), str(tmp_path), str(KILLS), "10"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    counts = json.loads(proc.stdout.strip().splitlines()[-1])
    old_id, new_id = counts["run_ids"]
    assert old_id != new_id
    snapshots = sorted((tmp_path / "snapshots").iterdir())
    assert len(snapshots) == KILLS
    for snap in snapshots:
        assert sorted(p.name for p in snap.iterdir()) == [f"{STEM}.{e}" for e in ("json", "npz", "rrd")]
        ids = _ids(snap)
        assert len(ids) == 1 and ids <= {old_id, new_id}, (snap.name, ids)
        seed = read_npz(snap / f"{STEM}.npz").seed
        assert np.isfinite(read_rrd(snap / f"{STEM}.rrd").result.state).all() and seed in (0, 5)
    # the kills fell before and after the commit: both outcomes were seen (the delays reach
    # 1.3 x a write measured just before, so ~1/4 of the kills come after a whole write)
    assert counts["old"] >= 1 and counts["new"] >= 1, counts
    assert counts["temporaries_left"] == 0, counts
    assert counts["after_next_run"] == [f"{STEM}.{e}" for e in ("json", "npz", "rrd")], counts


# ---------------------------------------------------------------- the journal, step by step


class _Killed(BaseException):
    """Stands for SIGKILL at one exact point of write_run."""


def _runs():
    from kill_writer import two_runs  # tests/ is on sys.path (pytest's rootdir import)

    return two_runs(0.05)


def _ids(folder):
    return {json.loads((folder / f"{STEM}.json").read_text())["run_id"],
            read_npz(folder / f"{STEM}.npz").run_id, read_rrd(folder / f"{STEM}.rrd").meta["run_id"]}


def test_a_kill_after_the_commit_point_is_rolled_forward(tmp_path, monkeypatch):
    import os

    from mjfault import record
    from mjfault.cli import main
    from mjfault.record import writer

    old, new = _runs()
    record.write_run(*old, tmp_path, STEM)
    real_replace, renames = os.replace, []

    def dies_after_the_journal(src, dst):
        if Path(dst).name == f"{STEM}.npz":  # the journal is in place, .rrd already renamed
            raise _Killed
        renames.append(Path(dst).name)
        real_replace(src, dst)

    monkeypatch.setattr(writer.os, "replace", dies_after_the_journal)
    try:
        record.write_run(*new, tmp_path, STEM)
    except _Killed:
        pass
    monkeypatch.setattr(writer.os, "replace", real_replace)
    assert f".{STEM}.commit" in renames and (tmp_path / f".{STEM}.commit").exists()
    # a mix on disk until someone touches the set: inspect completes the commit first
    assert main(["inspect", str(tmp_path / f"{STEM}.rrd")]) == 0
    assert _ids(tmp_path) == {new[0].run_id}
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"{STEM}.{e}" for e in ("json", "npz", "rrd")]


def test_a_kill_before_the_commit_point_leaves_the_old_set(tmp_path, monkeypatch):
    from mjfault import record
    from mjfault.record import writer

    old, new = _runs()
    record.write_run(*old, tmp_path, STEM)
    real = writer._write_json_raw

    def dies_writing_the_json(doc, path):
        real(doc, path)
        raise _Killed  # the temporaries are complete, the journal not yet written

    monkeypatch.setattr(writer, "_write_json_raw", dies_writing_the_json)
    monkeypatch.setattr(writer.Path, "unlink", lambda self, missing_ok=False: None)  # SIGKILL cleans nothing
    try:
        record.write_run(*new, tmp_path, STEM)
    except _Killed:
        pass
    monkeypatch.undo()
    writer.temp_for(tmp_path / f".{STEM}.commit")  # as if killed while writing the journal
    assert len([p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]) == 4
    assert _ids(tmp_path) == {old[0].run_id}
    record.write_run(*new, tmp_path, STEM)  # the next run removes them
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"{STEM}.{e}" for e in ("json", "npz", "rrd")]
    assert _ids(tmp_path) == {new[0].run_id}


def test_a_damaged_journal_is_an_error_naming_it(tmp_path, capsys):
    from mjfault.cli import main
    from mjfault import record

    old, _ = _runs()
    record.write_run(*old, tmp_path, STEM)
    (tmp_path / f".{STEM}.commit").write_text('{"moves": [["../../etc/passwd", "x"]]}')
    assert main(["inspect", str(tmp_path / f"{STEM}.rrd")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f".{STEM}.commit" in err and "damaged commit journal" in err
