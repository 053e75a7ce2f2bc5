"""Reference results of the quick studies, for the test that a refactoring changes no number.

``python -m tests.golden.make`` reruns the quick configuration of every study listed in
:data:`STUDIES` and writes its summary (measured times taken out, as the report does) to
``tests/golden/<study>.json``.  ``tests/test_results_unchanged.py`` reruns them and compares
byte for byte; rewrite the files with this command only when a result is meant to change.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from traydesign.parallel import single_threaded_blas
from traydesign.report.timings import split_timings
from traydesign.study import configure, get

HERE = Path(__file__).resolve().parent
#: the studies whose numbers pass through every layer: the engines, the planner, the scoreboard,
#: the Monte Carlo and the waiter (quick configurations, a few seconds to a minute each)
STUDIES = ("controllers", "robustness", "waiter", "fastest-transport", "mujoco-crosscheck", "hardware-slip",
           "liquid-handling", "param-variation", "swing-attenuation", "integral-term", "pump-failure",
           "hardware-profiles", "conventions")


def canonical(name: str) -> str:
    """The quick study's summary without measured times, as sorted, indented JSON text, computed
    as every command and worker computes: BLAS on one thread (the last digits of some results,
    e.g. the waiter's MPC design, depend on the thread count; whichever test ran a command before
    would otherwise decide them)."""
    single_threaded_blas()
    mod = get(name)
    out = mod.run(configure(mod, True, None), jobs=1, progress=False)
    kept, _ = split_timings(out.summary)
    return json.dumps(kept, indent=1, sort_keys=True, allow_nan=True) + "\n"


def main(argv: list[str]) -> int:
    for name in argv or STUDIES:
        (HERE / f"{name}.json").write_text(canonical(name))
        print(name, "written")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
