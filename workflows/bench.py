"""The benchmark a researcher runs: ``hybridgran bench`` with a suite, optionally with PySPH installed
beside it (not a hybridgran dependency) and a converged DEM run as the SPH's reference.

    python workflows/bench.py --out runs/bench-full                       # the full suite (~1 h, 2 cores)
    python workflows/bench.py --out runs/bench-full --install-pysph .bench-pysph
    python workflows/bench.py --out runs/bench-full --dem-reference runs/dem_full/lammps_one-sided
    python workflows/bench.py --suite quick --out bench-quick         # ~3 min
    python workflows/bench.py --smoke --out bench-smoke               # seconds (tests)

``--install-pysph DIR`` makes a virtual environment in DIR with ``pip install pysph==1.0b2`` (built from
its sdist; minutes) and points the bench at it through ``HYBRIDGRAN_PYSPH_PYTHON``; if the build fails
the bench records "pysph: unavailable (reason)" and goes on. Run it on a quiet machine: the numbers
are timings. OUT/README_table.md is the README's table; OUT/bench.json and OUT/*.csv the full tables.
"""

import argparse
import os
import sys
from pathlib import Path


def main(argv=None):
    from hybridgran.bench.suite import SECTIONS, SUITES, run_bench

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True, type=Path)
    p.add_argument("--suite", default="full", choices=sorted(SUITES))
    p.add_argument("--smoke", action="store_true", help="the smoke suite (every section at its smallest)")
    p.add_argument("--dem-reference", type=Path, help="a hybridgran crosscheck output of the same scene")
    p.add_argument("--install-pysph", type=Path, metavar="DIR", help="venv with pysph==1.0b2 for the peer")
    p.add_argument("--no-peer", action="store_true")
    p.add_argument("--only", default="", help=f"comma list of sections: {', '.join(SECTIONS)}")
    p.add_argument("--jobs", type=int, default=2, help="stability cases run side by side (as hybridgran bench)")
    p.add_argument("--scheduler", help="Dask scheduler address for the stability sweep, or 'pool'")
    args = p.parse_args(argv)
    suite = "smoke" if args.smoke else args.suite
    if args.install_pysph:
        from hybridgran.bench.peer import install_pysph

        try:
            os.environ["HYBRIDGRAN_PYSPH_PYTHON"] = str(install_pysph(args.install_pysph))
        except Exception as exc:  # noqa: BLE001 - the peer is optional: record why and go on
            print(f"pysph: unavailable (install failed: {exc})", file=sys.stderr)
    only = tuple(s.strip() for s in args.only.split(",") if s.strip())
    data = run_bench(
        suite,
        args.out,
        dem_reference=args.dem_reference,
        peer=False if args.no_peer else None,
        only=only,
        workers=args.jobs,
        scheduler=args.scheduler,
    )
    print((args.out / "README_table.md").read_text())
    return 1 if any(s["status"] == "failed" for s in data["sections"].values()) else 0


if __name__ == "__main__":
    sys.exit(main())
