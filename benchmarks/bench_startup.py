"""First contact: CPU time of ``omnical --help`` and ``omnical info LOG`` against a baseline.

Each command runs ``--repeat`` times in a fresh interpreter (the way a user starts it); the
CPU time (user + system) of each child is taken from ``resource.getrusage`` and the median is
printed beside the baseline: the figures measured on ``main`` at 2dc683e (before the lazy
imports of the subcommand registration), or, with ``--baseline-src DIR``, measured now from
the sources in ``DIR`` (a checkout, or ``git archive main calib sim | tar -x -C DIR``), run
with the same interpreter and installed packages.

    python benchmarks/bench_startup.py [--repeat 5] [--log datasets/omr4_c_circle.mcap]
                                       [--baseline-src DIR]
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: The smallest bundled log.
DEFAULT_LOG = ROOT / "datasets" / "omr4_c_circle.mcap"
#: CPU s (user + system) measured on main at 2dc683e, two runs each, the machine's two cores
#: shared (load about 3): omnical --help 2.30 and 2.35, omnical info omr4_a_exciting.mcap 2.47
#: and 2.36.
BASELINE_CPU_S = {"--help": 2.3, "info": 2.4}
#: The goal of issue 17, item 7.
TARGET_CPU_S = 0.5
_RUN = "import sys; from calib.cli.main import main; sys.argv[0] = 'omnical'; sys.exit(main())"


def cpu_seconds(argv: Sequence[str], src: Path | None = None) -> float:
    """CPU time (user + system, s) of one ``omnical ARGV`` in a fresh interpreter.

    Parameters
    ----------
    argv : sequence of str
        The arguments after ``omnical``.
    src : Path, optional
        Run the ``calib`` and ``sim`` sources found in this folder instead of the installed
        ones (put first on ``PYTHONPATH``).
    """
    env = dict(os.environ)
    if src is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(src), env.get("PYTHONPATH", "")]).rstrip(
            os.pathsep)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run([sys.executable, "-c", _RUN, *argv], env=env, cwd=src or ROOT, check=False,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def median_cpu(argv: Sequence[str], repeat: int, src: Path | None = None) -> float:
    """Median of :func:`cpu_seconds` over ``repeat`` runs."""
    return statistics.median(cpu_seconds(argv, src) for _ in range(repeat))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeat", type=int, default=5, help="runs per command (median)")
    ap.add_argument("--log", type=Path, default=DEFAULT_LOG, help="log for omnical info")
    ap.add_argument("--baseline-src", type=Path, metavar="DIR",
                    help="measure the baseline from the sources in DIR")
    a, _ = ap.parse_known_args()
    commands = {"--help": ["--help"], "info": ["info", str(a.log.resolve())]}
    print(f"CPU time (user + system), median of {a.repeat} runs; target {TARGET_CPU_S:g} s")
    print(f"{'command':<24} {'baseline_s':>10} {'now_s':>8} {'ratio':>6}")
    for name, argv in commands.items():
        now = median_cpu(argv, a.repeat)
        base = (median_cpu(argv, a.repeat, a.baseline_src.resolve()) if a.baseline_src
                else BASELINE_CPU_S[name])
        label = f"omnical {name}" if name == "--help" else f"omnical info {a.log.name}"
        print(f"{label:<24} {base:>10.2f} {now:>8.2f} {base / now:>6.1f}"
              + ("" if now <= TARGET_CPU_S else "  (above target)"))
    if not a.baseline_src:
        print("baseline: measured on main at 2dc683e (--baseline-src DIR measures it now)")


if __name__ == "__main__":
    main()
