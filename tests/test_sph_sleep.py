"""Settled particles put to sleep (hybridgran.sph.kernels.sleep): who sleeps, who wakes, and that a
sleeping bed still carries its neighbours."""

import numpy as np
import pytest

from hybridgran.config.scene import load_scene
from hybridgran.sph.kernels.neighbours import NeighbourList
from hybridgran.sph.kernels.sleep import awake_set, dummies_read, update_sleep
from hybridgran.sph.run import Run

S = 1e-3


def awake(quiet, n_quiet):
    return awake_set(quiet, n_quiet, np.zeros((len(quiet), 3)))[0]


def row_of(n, fast=()):
    pos = np.column_stack([(np.arange(n) + 0.5) * S, np.full(n, 0.5 * S)])
    vel = np.zeros((n, 2))
    for i in fast:
        vel[i, 0] = 0.01
    nl = NeighbourList(2.5 * S, 0.0).build(pos, n)  # neighbours: up to 2 spacings away
    return pos, vel, nl


def steps(vel, nl, quiet, n_quiet, k):
    n = len(vel)
    changes = 0
    near = np.zeros(n, np.uint8)
    for _ in range(k):
        changes += update_sleep(
            n, vel, np.ones((n, 4)), np.ones((n, 2)), nl.nbr, nl.nnb, awake(quiet, n_quiet), quiet, n_quiet, 1e-3, near
        )[0]
    return changes


def test_quiet_particles_sleep_after_n_quiet_steps_but_not_beside_a_fast_one():
    n = 12
    pos, vel, nl = row_of(n, fast=[0])
    vel[6, 0] = 5e-4  # slow: sleeps all the same
    quiet = np.zeros(n, np.int64)
    assert steps(vel, nl, quiet, 5, 4) == 0 and len(awake(quiet, 5)) == n
    steps(vel, nl, quiet, 5, 1)
    asleep = quiet >= 5
    # particle 0 is fast, 1 and 2 are within two spacings of it: awake; the rest sleep
    assert not asleep[:3].any() and asleep[3:].all()
    assert vel[6, 0] == 0.0  # a sleeper's velocity is zeroed
    np.testing.assert_array_equal(awake(quiet, 5), [0, 1, 2])


def test_a_sleeper_wakes_when_a_neighbour_moves():
    n = 12
    pos, vel, nl = row_of(n)
    quiet = np.full(n, 5, np.int64)  # all asleep
    vel[8, 0] = 0.02  # 8 is kicked (by an awake neighbour's push)
    quiet[8] = 0
    assert steps(vel, nl, quiet, 5, 1) == 4  # 6, 7, 9, 10 wake
    np.testing.assert_array_equal(awake(quiet, 5), [6, 7, 8, 9, 10])


BED = {
    "physics.dimension": 2,
    "column.width_m": 0.05,
    "column.height_m": 0.04,
    "sph.spacing_m": 0.0025,
    "physics.side_wall_friction": False,
    "walls.remove": [],
    "physics.settle_time_s": 0.06,
    "sph.t_end_s": 0.03,
    "sph.stop_at_rest": False,
    "sph.sleep_speed_mps": 1e-3,
    "sph.sleep_after_s": 0.005,
    "output.vtu": False,
    "output.figures": False,
}


@pytest.fixture(scope="module")
def sleeping_bed():
    run = Run(load_scene("one-sided", BED), progress=False)
    run.settle()
    z0 = run.p.pos[: run.p.nf, 1][np.argsort(run.p.ids)].copy()
    run.collapse()
    return run, z0


def test_a_bed_at_rest_in_its_box_falls_asleep_and_stays_put(sleeping_bed):
    run, z0 = sleeping_bed
    p = run.p
    order = np.argsort(p.ids)
    assert run.summary()["asleep_at_end"] == p.nf
    assert len(run.stepper.active(p)) == 0
    assert np.all(p.vel[: p.nf] == 0.0)
    np.testing.assert_allclose(p.pos[: p.nf, 1][order], z0, atol=0.01 * run.setup.spacing)
    # the frozen stress still carries the weight above (as test_sph_solver's bed: 15 %, 3 spacings in)
    s = run.setup.spacing
    x, z = p.pos[: p.nf, 0], p.pos[: p.nf, 1]
    top = z.max() + 0.5 * s
    sel = (x > 3 * s) & (x < run.scene.lattice[0] * s - 3 * s) & (z > 3 * s) & (z < top - 3 * s)
    ref = p.rho[: p.nf].mean() * run.setup.gravity * (top - z)
    assert sel.sum() > 10
    assert np.max(np.abs(p.sig_s[: p.nf, 2] - ref)[sel] / ref[sel]) < 0.15


COLLAPSE = {  # to rest: the embedded law's frictional bed stops by ~1.1 s (docs/measurements.md)
    "physics.dimension": 2,
    "sph.spacing_m": 0.004,
    "sph.t_end_s": 1.5,
    "physics.side_wall_friction": False,
    "output.vtu": False,
    "output.figures": False,
}


@pytest.mark.parametrize("filter_every", [0, 30])
def test_a_collapse_with_sleep_lands_where_it_lands_without(tmp_path, filter_every):
    """The skip's contract at the coarse paper bed: the same deposit within one spacing, and the
    resting bed asleep, at the scene's default sleep speed. Both runs go on to t_end past rest
    (stop_at_rest off): how much sleeps when a run stops at rest depends on when the bed reaches it.
    A faster sleep speed freezes a creeping front early (docs/measurements.md)."""
    from hybridgran.sph.run import run_collapse

    settings = {**COLLAPSE, "sph.density_filter_every": filter_every, "sph.stop_at_rest": False}
    off = run_collapse(
        load_scene("one-sided", {**settings, "sph.sleep_speed_mps": 0.0}), out_dir=tmp_path / "off", progress=False
    )
    on = run_collapse(load_scene("one-sided", settings), out_dir=tmp_path / "on", progress=False)  # default sleep
    assert off["asleep_at_end"] == 0 and on["asleep_at_end"] > 0.95 * on["n_particles"]
    assert abs(on["runout_m"] - off["runout_m"]) <= 0.004 + 1e-12
    assert abs(on["final_height_m"] - off["final_height_m"]) <= 0.004 + 1e-12
    assert on["at_rest"]


def test_the_table_gives_rows_to_the_awake_only_and_a_woken_sleeper_the_row_of_the_build():
    n = 12
    pos = np.column_stack([(np.arange(n) + 0.5) * S, np.full(n, 0.5 * S)])
    asleep = np.ones(n, np.uint8)
    asleep[:3] = 0  # 0, 1, 2 awake
    full = NeighbourList(2.5 * S, 0.0).build(pos, n)
    nl = NeighbourList(2.5 * S, 0.0).build(pos, n, asleep)
    np.testing.assert_array_equal(nl.nnb[:3], full.nnb[:3])
    assert np.all(nl.nnb[3:] == 0)
    for i in range(3):
        assert set(nl.nbr[i, : nl.nnb[i]]) == set(full.nbr[i, : full.nnb[i]])
    # a sleeper woken gets the row the build would have given it
    assert nl.fill_rows(np.array([3, 7, 9]), n)
    for i in (3, 7, 9):
        assert set(nl.nbr[i, : nl.nnb[i]]) == set(full.nbr[i, : full.nnb[i]]) and nl.nnb[i] == 4


def test_awake_set_flags_a_sleeper_in_tension_and_dummies_read_lists_those_next_to_an_awake_particle():
    quiet = np.array([0, 7, 9, 2])
    art = np.zeros((6, 3))
    art[3, 1] = 1.0  # awake: not a sleeper in tension
    act, tension = awake_set(quiet, 5, art)
    np.testing.assert_array_equal(act, [0, 3])
    assert not tension
    art[2, 0] = -0.5
    assert awake_set(quiet, 5, art)[1]
    # dummies 4 and 5 (nf = 4): 4 lists sleepers 1 and 2 only, 5 lists 2 and the awake 3
    nbr = np.array([[0, 0], [0, 0], [0, 0], [0, 0], [1, 2], [2, 3]], np.int32)
    nnb = np.array([0, 0, 0, 0, 2, 2])
    np.testing.assert_array_equal(dummies_read(4, 6, nbr, nnb, quiet, 5), [5])
    np.testing.assert_array_equal(dummies_read(4, 6, nbr, nnb, np.zeros(4, np.int64), 5), [4, 5])


@pytest.mark.parametrize("dimension", [2, 3])
def test_the_dummies_left_stale_are_never_read(dimension):
    """The wall extrapolation skips the dummies with no awake neighbour (Stepper.dummies): a step
    gives the awake particles the same accelerations as a step that extrapolates every dummy."""
    settings = {**COLLAPSE, "physics.dimension": dimension}
    if dimension == 3:  # the quasi-3-D bed of test_sph_quasi3d: 2 mm spacing in a 6 mm channel
        settings.update(
            {"column.depth_m": 0.006, "sph.spacing_m": 0.002, "column.width_m": 0.04, "column.height_m": 0.03}
        )

    def settled_half_asleep():
        run = Run(load_scene("one-sided", settings), progress=False)
        run.settle()
        p = run.p
        run.stepper.enable_sleep(1e-3, 5)
        far = p.pos[: p.nf, 0] > 0.5 * p.pos[: p.nf, 0].max()  # the outer half sleeps, with the floor under it
        p.quiet[far] = 5
        p.vel[: p.nf][far] = 0.0  # as falling asleep does; its dummies keep stale values
        return run.stepper, p

    st, p = settled_half_asleep()
    full, q = settled_half_asleep()
    full.dummies = lambda q: np.arange(q.nf, len(q.pos), dtype=np.int64)
    dt = st.time_step(p)
    skipped = st.dummies(st.neighbours(p))
    assert 0 < len(skipped) < len(p.pos) - p.nf
    a = st.step(p, dt)
    b = full.step(q, dt)
    act = st.active(a)
    np.testing.assert_array_equal(a.acc[act], b.acc[act])
    np.testing.assert_array_equal(a.pos[: a.nf], b.pos[: b.nf])
