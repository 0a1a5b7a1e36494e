"""``python -m hybridgran.bench.probe FUNCTION JSON``: run one measurement of :mod:`hybridgran.bench.memory`
(``memory_probe``, ``postprocess_probe``) in a process of its own, with the keyword arguments JSON,
and print its result as one line ``BENCH-RESULT <json>`` (a fresh process: its peak memory is the
measurement's alone)."""

import json
import sys

PROBES = ("memory_probe", "postprocess_probe")
RESULT_PREFIX = "BENCH-RESULT "


def main(argv=None):
    function, kwargs = sys.argv[1:] if argv is None else argv
    if function not in PROBES:
        raise SystemExit(f"unknown probe {function!r}; one of {', '.join(PROBES)}")
    from hybridgran.bench import memory

    out = getattr(memory, function)(**json.loads(kwargs))
    print(RESULT_PREFIX + json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
