"""``python -m hybridgran.bench.timed_cli ARGS``: ``hybridgran ARGS`` that also prints its own CPU time
(user + system, without its children: the engine) to stderr as ``BENCH-SELF-CPU <seconds>`` when it exits."""

import atexit
import resource
import sys


def _report():
    usage = resource.getrusage(resource.RUSAGE_SELF)
    print(f"BENCH-SELF-CPU {usage.ru_utime + usage.ru_stime!r}", file=sys.stderr)


def main(argv=None):
    from hybridgran.cli import main as hybridgran_main

    atexit.register(_report)
    return hybridgran_main(argv)


if __name__ == "__main__":
    sys.exit(main())
