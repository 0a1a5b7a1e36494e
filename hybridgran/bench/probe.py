"""``python -m hybridgran.bench.probe FUNCTION JSON``: run one measurement (:data:`PROBES`: the memory
probes of :mod:`hybridgran.bench.memory`, the size probes of :mod:`hybridgran.bench.scaling`,
a collapse run of :mod:`hybridgran.bench.depth`) in a
process of its own, with the keyword arguments JSON, and print its result as one line
``BENCH-RESULT <json>`` (a fresh process: its peak memory is the measurement's alone)."""

import importlib
import json
import sys

PROBES = {
    "memory_probe": "hybridgran.bench.memory",
    "postprocess_probe": "hybridgran.bench.memory",
    "scaling_probe": "hybridgran.bench.scaling",
    "warm_up_probe": "hybridgran.bench.scaling",
    "collapse_probe": "hybridgran.bench.depth",
}
RESULT_PREFIX = "BENCH-RESULT "


def main(argv=None):
    function, kwargs = sys.argv[1:] if argv is None else argv
    if function not in PROBES:
        raise SystemExit(f"unknown probe {function!r}; one of {', '.join(PROBES)}")
    out = getattr(importlib.import_module(PROBES[function]), function)(**json.loads(kwargs))
    print(RESULT_PREFIX + json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
