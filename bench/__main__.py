"""`python -m bench` (= `make bench`): run every bench/bench_*.py in turn, go on past failures, and exit
non-zero if any failed (a benchmark fails when it misses a target), then list every missed target. `python -m bench recorder bus` runs only the scripts whose names contain a word."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main(words: list[str]) -> int:
    scripts = [s for s in sorted(HERE.glob("bench_*.py")) if not words or any(w in s.stem for w in words)]
    failed, missed = [], []
    for script in scripts:
        print(f"== {script.name}", flush=True)
        t0 = time.monotonic()
        with subprocess.Popen([sys.executable, str(script)], cwd=HERE.parent, stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True, bufsize=1) as proc:
            for line in proc.stdout:  # shown as it comes; the missed targets are kept for the summary
                print(line, end="", flush=True)
                if "MISSES" in line:
                    missed.append(f"{script.name}: {line.strip()}")
        rc = proc.returncode
        print(f"== {script.name}: {'ok' if rc == 0 else f'FAILED (exit {rc})'} in {time.monotonic() - t0:.1f} s\n",
              flush=True)
        if rc != 0:
            failed.append(script.name)
    print(f"{len(scripts) - len(failed)} of {len(scripts)} benchmarks ran cleanly" +
          (f"; failed: {', '.join(failed)}" if failed else ""))
    if missed:
        print("targets missed:\n  " + "\n  ".join(missed))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
