"""Worker processes under the spawn start method (the default on macOS and Windows): ``solve(jobs=2)`` gives the
same design as the serial, in-process solve. Spawned workers share nothing with the parent but what is pickled
to them, so a worker that relied on inherited (forked) memory would fail here."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
from conftest import ROOT

import qftopt

PROBLEM = ROOT / "problems" / "unstable_family.toml"

SCRIPT = """
import json, multiprocessing as mp, sys
if __name__ == "__main__":
    mp.set_start_method("spawn")
    import qftopt
    sol = qftopt.solve(qftopt.load_problem(sys.argv[1]), starts=2, jobs=2, progress=lambda msg: None, prove_time=None,
                       bound_time=None)
    print(json.dumps({"method": mp.get_start_method(), "status": sol.status, "objective": sol.best.objective,
                      "starts": [r.status for r in sol.starts], "num": sol.design.controller.num.tolist()}))
"""


def test_solve_with_two_spawned_workers_matches_the_serial_solve(tmp_path):
    script = tmp_path / "spawned.py"
    script.write_text(SCRIPT, encoding="utf-8")
    done = subprocess.run([sys.executable, str(script), str(PROBLEM)], capture_output=True, text=True, cwd=tmp_path,
                          timeout=300, check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    spawned = json.loads(done.stdout.strip().splitlines()[-1])
    # no proof: its wall-clock budget would make the two runs differ on a loaded machine
    serial = qftopt.solve(qftopt.load_problem(PROBLEM), starts=2, jobs=1, prove_time=None, bound_time=None)
    assert spawned["method"] == "spawn"
    assert spawned["status"] == serial.status == "verified"
    assert spawned["starts"] == [r.status for r in serial.starts]
    assert spawned["objective"] == serial.best.objective  # the same deterministic computation, in another process
    np.testing.assert_allclose(spawned["num"], serial.design.controller.num, rtol=1e-12)
