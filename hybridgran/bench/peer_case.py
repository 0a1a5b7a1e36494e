"""The PySPH peer case (:mod:`hybridgran.bench.peer`): PySPH's 2-D dam break, timed; a script run by
the interpreter that has PySPH, which need not have hybridgran, so it imports numpy, scipy and PySPH
only. Usage: ``python peer_case.py DX N_STEPS OUT_DIR``; prints ``BENCH-RESULT {json}``."""

import json
import sys
import time


def pairs_within(points, n_moving, support):
    """Pairs (i < n_moving, j != i any) of ``points`` (N, d) closer than ``support`` (strictly): the
    definition of :func:`hybridgran.bench.throughput.pairs_in_support`, here without a neighbour table (this
    runs inside the PySPH interpreter, so numpy and scipy only)."""
    import numpy as np
    from scipy.spatial import cKDTree

    within = cKDTree(points).query_ball_point(points[:n_moving], r=np.nextafter(support, 0.0), return_length=True)
    return int(np.sum(within) - n_moving)  # each point finds itself


def dam_break(dx, n_steps, out):
    """Build PySPH's dam break with h and m from ``dx``, run a few warm-up steps, then time ``n_steps``;
    returns the result dict."""
    import numpy as np
    from pysph.base.kernels import WendlandQuintic
    from pysph.base.utils import get_particle_array
    from pysph.solver.application import Application
    from pysph.sph.scheme import WCSPHScheme

    ro, g, hdx, H, W, L = 1000.0, 9.81, 1.3, 2.0, 1.0, 4.0
    co = 10.0 * np.sqrt(2 * g * H)
    h = hdx * dx
    dt = 0.125 * h / co

    def block(x0, x1, y0, y1):
        x, y = np.mgrid[x0 + dx / 2 : x1 : dx, y0 + dx / 2 : y1 : dx]
        return x.ravel(), y.ravel()

    class DamBreak(Application):
        def create_particles(self):
            xf, yf = block(0.0, W, 0.0, H)
            layers = 3
            xo, yo = block(-layers * dx, L + layers * dx, -layers * dx, L)
            wall = (xo < 0) | (xo > L) | (yo < 0)
            fluid = get_particle_array(name="fluid", x=xf, y=yf, h=h, m=ro * dx * dx, rho=ro)
            boundary = get_particle_array(name="boundary", x=xo[wall], y=yo[wall], h=h, m=ro * dx * dx, rho=ro)
            self.scheme.setup_properties([fluid, boundary])
            return [fluid, boundary]

        def create_scheme(self):
            return WCSPHScheme(
                ["fluid"],
                ["boundary"],
                dim=2,
                rho0=ro,
                c0=co,
                h0=h,
                hdx=hdx,
                gy=-g,
                alpha=0.1,
                beta=0.0,
                gamma=7.0,
                hg_correction=True,
                tensile_correction=False,
            )

        def configure_scheme(self):
            self.scheme.configure_solver(
                kernel=WendlandQuintic(dim=2), dt=dt, tf=n_steps * dt, adaptive_timestep=False, pfreq=10**9
            )

    app = DamBreak(fname="dam_break")
    start = time.perf_counter()
    app.setup(["--disable-output", "-d", out + "/run", "-q"])  # generates and compiles the Cython
    app.solver.set_final_time(5 * dt)
    app.solver.solve(False)
    setup_time = time.perf_counter() - start
    stamps = []
    app.solver.add_post_step_callback(lambda solver: stamps.append(time.perf_counter()))
    app.solver.set_final_time(app.solver.t + (n_steps + 1) * dt)
    app.solver.solve(False)
    steps = len(stamps) - 1  # timed: from the end of the first of these steps to the end of the last
    wall = stamps[-1] - stamps[0]
    fluid, boundary = app.particles
    pts = np.column_stack([np.concatenate([fluid.x, boundary.x]), np.concatenate([fluid.y, boundary.y])])
    nf = len(fluid.x)
    support = 2.0 * h  # WendlandQuintic's radius_scale
    pairs = pairs_within(pts, nf, support)
    return {
        "n_particles": nf,
        "n_boundary": len(boundary.x),
        "n_steps": steps,
        "dx_m": dx,
        "h_m": h,
        "support_m": support,
        "dt_s": dt,
        "wall_time_s": wall,
        "setup_and_compile_wall_time_s": setup_time,
        "pairs_per_step": pairs,
        "neighbours_per_particle": pairs / nf,
        "particle_steps_per_s": nf * steps / wall,
        "pair_interactions_per_s": pairs * steps / wall,
    }


if __name__ == "__main__":
    print("BENCH-RESULT " + json.dumps(dam_break(float(sys.argv[1]), int(sys.argv[2]), sys.argv[3])))
