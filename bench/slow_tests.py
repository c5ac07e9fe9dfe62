"""The tests marked slow: each longer than a minute, so outside the suite that CI runs.

    python bench/slow_tests.py [PYTEST ARGS ...]

They check the same promises as their quick siblings, harder: where the suite kills a run at each
point where its folder changes in kind (a file's first write, its end, its rename, a pruning),
the slow test kills at the points either side of each too, and at points spread over the chunks
written in between; the mask recovery of the synthetic env on a second seed; SAC's steady update
sent back through dynamo by each kind of change to what its program was compiled for (five
compiles); and GRD's model step compiled at one thread and then at two in an empty cache. Runs ``pytest -m
slow`` and writes its report, with each test's time, to
``bench/out/slow_tests.txt``.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main(argv: list[str]) -> int:
    out = ROOT / "bench" / "out" / "slow_tests.txt"
    out.parent.mkdir(parents=True, exist_ok=True)
    cmd = [sys.executable, "-m", "pytest", "-m", "slow", "-q", "-p", "no:cacheprovider", "--durations=0", *argv]
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True,
                       env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")})
    report = f"$ {' '.join(['python', '-m', 'pytest', *cmd[3:]])}\n{r.stdout}{r.stderr}"
    out.write_text(report)
    print(report, end="")
    print(f"{out.relative_to(ROOT)} written")
    return r.returncode


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
