"""Helper of test_one_set.py: SIGKILL a writer of a run's files at random moments.

Run as a script (its own process, so that every fork happens before rerun has started a
thread): ``python tests/kill_writer.py FOLDER ROUNDS SEED``. It simulates one short run
with two seeds, writes the first set into FOLDER, then ROUNDS times forks a child that
writes the other set and kills it with SIGKILL after a random delay (up to 1.3 x a
measured write), recovers the folder as the next run would and copies what it holds to
FOLDER/snapshots/<round>/ for the test to read. Prints one JSON line of counts.
"""

import json
import os
import random
import shutil
import signal
import sys
import time
from pathlib import Path

from mjfault.config import load_scenario
from mjfault.pipeline import run_document, run_id
from mjfault.record import recover, write_run
from mjfault.sim.runner import Session

STEM = "flexible-link-healthy.nominal"


def two_runs(duration: float) -> list:
    """(result, metrics document) of one short run with seeds 0 and 5, as write_run takes them."""
    scenario = load_scenario("flexible-link-healthy", duration=duration)
    sets = []
    for s in (0, 5):
        result = Session(scenario, "nominal", s).run()
        result.run_id = run_id(scenario, "nominal", s)
        sets.append((result, run_document(result)))
    return sets


def main(folder: Path, rounds: int, seed: int) -> None:
    sets = two_runs(0.2)
    run = folder / "run"

    def write_in_child(which: int) -> int:
        pid = os.fork()
        if pid == 0:  # the child: write one set, leave without cleanup handlers
            try:
                write_run(*sets[which], run, STEM)
            finally:
                os._exit(0)
        return pid

    durations = []
    for _ in range(3):  # the old set, written three times: the median is a write's length
        t0 = time.perf_counter()
        os.waitpid(write_in_child(0), 0)
        durations.append(time.perf_counter() - t0)
    write_s = sorted(durations)[1]
    rng = random.Random(seed)
    current, counts = 0, {"old": 0, "new": 0, "rolled_forward": 0, "temporaries_left": 0}
    for r in range(rounds):
        other = 1 - current
        pid = write_in_child(other)
        time.sleep(rng.uniform(0.0, 1.3 * write_s))
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
        counts["rolled_forward"] += recover(run, STEM)
        counts["temporaries_left"] += sum(p.name.startswith(".") for p in run.iterdir())
        snap = folder / "snapshots" / f"{r:03d}"
        shutil.copytree(run, snap)
        found = json.loads((run / f"{STEM}.json").read_text())["run_id"]
        now = [s[0].run_id for s in sets].index(found)
        counts["new" if now == other else "old"] += 1
        current = now
    os.waitpid(write_in_child(1 - current), 0)  # the next run, not killed
    counts["after_next_run"] = sorted(p.name for p in run.iterdir())
    counts["run_ids"] = [s[0].run_id for s in sets]
    counts["write_s"] = write_s
    print(json.dumps(counts))


if __name__ == "__main__":
    main(Path(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]))
