"""Issue 6: peak RSS of ``lislam run`` on a 10-minute and a 1-hour log.

    python benchmarks/memory.py [--workdir DIR]

Runs ``benchmarks/end_to_end.py`` for the durations 600 s and 3600 s (logs generated
once and kept in ``--workdir``) and prints the peak resident set of each run, with the
1-hour run's growth over the 10-minute one (target: within 50 MB).
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import end_to_end

if __name__ == "__main__":
    sys.argv[1:1] = ["--durations", "600", "3600"]
    end_to_end.main()
