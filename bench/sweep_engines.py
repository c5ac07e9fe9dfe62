"""Plain Ray tasks against Ray Tune as the sweep's engine, side by side in one run: the time from
start to the last of N trials done, for trials that each run one short process (a 2-second
sleep, so that the engines' own overhead shows), and what each engine leaves on disk.

    python bench/sweep_engines.py [--trials 8] [--out bench/out/sweep_engines.txt]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
WORK = [sys.executable, "-c", "import time; time.sleep(2)"]


def _trial(_=None) -> int:
    return subprocess.run(WORK).returncode


def plain(n: int, cpus: float) -> float:
    import ray

    t0 = time.perf_counter()
    ray.init(num_cpus=os.cpu_count(), include_dashboard=False, log_to_driver=False, object_store_memory=80 * 2 ** 20)
    task = ray.remote(num_cpus=cpus, max_retries=0)(_trial)
    assert ray.get([task.remote() for _ in range(n)]) == [0] * n
    ray.shutdown()
    return time.perf_counter() - t0


def tune(n: int, cpus: float, storage: Path) -> float:
    import ray
    from ray import tune as rt

    def trainable(config):
        _trial()
        return {"rc": 0}

    t0 = time.perf_counter()
    ray.init(num_cpus=os.cpu_count(), include_dashboard=False, log_to_driver=False, object_store_memory=80 * 2 ** 20)
    tuner = rt.Tuner(rt.with_resources(trainable, {"cpu": cpus}), param_space={"i": rt.grid_search(list(range(n)))},
                     run_config=rt.RunConfig(storage_path=str(storage), name="bench", verbose=0))
    results = tuner.fit()
    assert len(results) == n and not results.errors
    ray.shutdown()
    return time.perf_counter() - t0


def files_under(p: Path) -> tuple[int, int]:
    files = [f for f in p.rglob("*") if f.is_file()]
    return len(files), sum(f.stat().st_size for f in files)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=8)
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "out" / "sweep_engines.txt")
    a = ap.parse_args()
    cores = os.cpu_count() or 1
    cpus = cores / a.trials  # every trial at once: the floor is one trial's 2 s
    import ray

    with tempfile.TemporaryDirectory() as tmp:
        t_plain = plain(a.trials, cpus)
        t_tune = tune(a.trials, cpus, Path(tmp))
        n_files, size = files_under(Path(tmp))
    lines = [f"{a.trials} trials of one 2-second process each, all at once ({cores} cores, ray {ray.__version__})",
             f"plain Ray tasks: {t_plain:6.1f} s from ray.init to the last trial done; writes nothing of its own",
             f"Ray Tune:        {t_tune:6.1f} s; writes {n_files} files ({size / 1e3:.0f} KB) of its own trial state",
             f"ratio Tune / plain: {t_tune / t_plain:.2f}x"]
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
