"""The contact model of every deck (``lammps_inputs/granular_model.in``, and its LIGGGHTS mapping
``granular_model.liggghts.in``) against analytic one-sphere problems, in both engines.

Each case is a deck written to tmp_path that includes the shipped contact-model file with the
materials file's constants (glass beads, the quick cross-check's 1.5 mm grains, time step 0.05 of
the Rayleigh time: ~120 steps per impact) and runs spheres on the wall z = 0 (the decks'
``${wallcontact}``; LIGGGHTS ``wall/gran ... primitive``) or two spheres on each other:

(a) normal impact at 0.05 m/s, gravity off, on the wall and sphere on sphere: the rebound speed
    ratio is the restitution ``rest``. The coeff_restitution dashpot makes Hertzian restitution
    independent of the speed; the residual is the time step's (~1e-4), so 1 %. (LAMMPS' damping
    tsuji, which the decks used before, rebounds at 0.928 for rest = 0.9 and fails this by 3 %.)
(b) a sphere launched at v0 without spin on the wall, rolling resistance off (mu_r = 0): Coulomb
    sliding friction mu_w m g decelerates the centre (dv/dt = -mu_w g) and spins the sphere up
    (I dw/dt = mu_w m g R, I = 2/5 m R^2) until v = w R, at t* = 2 v0 / (7 mu_w g), with
    v = v0 - mu_w g t* = 5/7 v0 (angular momentum about the contact point is conserved). Checked: v
    at t*/2 and the final v and w R, 1 % (the Mindlin spring rings by ~its elastic slip
    mu_w m g / k_t, ~1e-5 m/s; the overlap changes the lever arm by ~5e-4; the trace is printed
    every 20 steps, 1e-3 of t*).
(c) a sphere rolling without slip at v0 on the wall, rolling resistance on: the SDS (LIGGGHTS epsd2)
    spring reaches its limit torque M = mu_r F_n R_eff within ~1e-4 rad of rolling and then slips at
    M. With the static friction F at the contact, m dv/dt = F and I dw/dt = -F R - M; rolling,
    dv/dt = R dw/dt, so (I + m R^2) dw/dt = -M, and for a solid sphere on a wall (R_eff = R,
    F_n = m g)
        dw/dt = -M / (7/5 m R^2) = -5 mu_r g / (7 R),   dv/dt = R dw/dt = -5/7 mu_r g.
    Checked on straight-line fits of w(t) and v(t) over 5-30 ms, 2 % (the fits' residual is the
    spring's ringing).
The engines are then compared with each other to 1 %: they share these laws
(hybridgran/engines/liggghts.py). LIGGGHTS has no Marshall twisting (torsionTorque is its rolling
model acting on twist): no case spins about the contact normal, so twisting is not compared.
"""

import math
import re

import numpy as np
import pytest

from hybridgran import engines
from hybridgran.config.materials import load_materials
from hybridgran.dem.collapse import QUICK_GRAIN_DIAMETER_M

MAT = load_materials()
RHO = MAT.density_kgm3
D = QUICK_GRAIN_DIAMETER_M
R = 0.5 * D
G = 9.81
V0 = 0.1  # m/s, sliding and rolling cases
V_IMPACT = 0.05  # m/s, a low-speed impact (overlap ~1 % of R)
DT_FACTOR = 0.05  # of the Rayleigh time: ~120 steps per impact

# The case decks: the atoms and their initial velocities and spins from atoms.data (LIGGGHTS' set
# command cannot set a spin), the contact model, the wall z = 0, then nrun steps printing
# "t vx vz wy" of atom 1 every `every` steps to trace.txt.
SETUP = {
    "lammps": """units           si
atom_style      sphere
atom_modify     map array
boundary        f f f
newton          off
comm_modify     vel yes
""",
    "liggghts": """atom_style      granular
atom_modify     map array
boundary        f f f
newton          off
communicate     single vel yes
units           si
""",
}
MODEL = {
    "lammps": """variable        Fref equal ${rho}*PI/6.0*${d}^3*${g}
include         ${inputs}/granular_model.in
fix             wall all wall/gran ${wallcontact} zplane 0.0 NULL
""",
    "liggghts": """include         ${inputs}/granular_model.liggghts.in
fix             wall all wall/gran model hertz tangential history rolling_friction ${rolling} &
                primitive type 2 zplane 0.0 torsionTorque ${torsion}
""",
}
RUN = """read_data       atoms.data
MODEL
neighbor        $(0.2*v_d) bin
neigh_modify    delay 0
timestep        ${dt}
fix             grav all gravity ${g} vector 0.0 0.0 -1.0
fix             integ all nve/sphere
group           first id 1
compute         om all property/atom omegay
compute         wy first reduce sum c_om
variable        t equal step*dt
variable        vx1 equal vx[1]
variable        vz1 equal vz[1]
variable        wy1 equal c_wy
fix             out all print ${every} "${t} ${vx1} ${vz1} ${wy1}" file trace.txt screen no
run             ${nrun}
"""


def write_atoms(path, spheres):
    """atoms.data with spheres [(x, z, vx, vz, wy)] of diameter D (atom type 2 is LIGGGHTS' wall type)."""
    lines = ["hybridgran contact case", "", f"{len(spheres)} atoms", "2 atom types"]
    lines += ["-0.02 0.02 xlo xhi", "-0.02 0.02 ylo yhi", "-0.001 0.02 zlo zhi", "", "Atoms", ""]
    lines += [f"{i + 1} 1 {D!r} {RHO!r} {x!r} 0.0 {z!r}" for i, (x, z, *_) in enumerate(spheres)]
    lines += ["", "Velocities", ""]
    lines += [f"{i + 1} {vx!r} 0.0 {vz!r} 0.0 {wy!r} 0.0" for i, (_, _, vx, vz, wy) in enumerate(spheres)]
    path.write_text("\n".join(lines) + "\n")


def _inputs(**overrides):
    """granular_model.in's inputs from the materials file (the 1.5 mm grains) and the time step."""
    inputs = {
        "d": D,
        "rho": RHO,
        "E": MAT.youngs_modulus_Pa,
        "nu": MAT.poisson_ratio,
        "rest": MAT.restitution,
        "mu": MAT.friction,
        "muw": MAT.wall_friction,
        "mur": MAT.rolling_friction,
        **overrides,
    }
    return inputs, DT_FACTOR * MAT.rayleigh_time_s(D)


def run_case(engine, run_dir, spheres, *, g=G, t_run, every=20, **overrides):
    """Run the case deck with ``spheres`` (see :func:`write_atoms`) in ``engine`` in ``run_dir``; the
    materials' inputs with ``overrides``. Returns the trace columns t, vx, vz, wy of atom 1."""
    inputs, dt = _inputs(**overrides)
    variables = {**inputs, "inputs": engines.DECK_DIR, "g": g, "dt": dt, "nrun": round(t_run / dt), "every": every}
    if engine == "liggghts":
        variables.update(rolling="epsd2", torsion="on")
    write_atoms(run_dir / "atoms.data", spheres)
    deck = run_dir / "case.in"
    deck.write_text(SETUP[engine] + RUN.replace("MODEL\n", MODEL[engine]))
    engines.get(engine).run(deck, variables, run_dir)
    return np.loadtxt(run_dir / "trace.txt", comments="#", ndmin=2).T


# ---- the cases: each returns its measured numbers -------------------------------------------------
MASS = RHO * math.pi / 6.0 * D**3
E_WALL = MAT.youngs_modulus_Pa / (2.0 * (1.0 - MAT.poisson_ratio**2))  # E* of a grain on a wall, both engines
STATIC_OVERLAP = (3.0 * MASS * G / (4.0 * E_WALL * math.sqrt(R))) ** (2.0 / 3.0)  # Hertz under m g
T_ROLL = 2.0 * V0 / (7.0 * MAT.wall_friction * G)  # (b): sliding ends


def impact_on_wall(engine, run_dir):
    t, vx, vz, wy = run_case(engine, run_dir, [(0.0, 1.05 * R, 0.0, -V_IMPACT, 0.0)], g=0.0, t_run=2e-3)
    return {"rebound_ratio": vz[-1] / V_IMPACT}


def impact_on_sphere(engine, run_dir):
    pair = [(-1.05 * R, 5 * R, V_IMPACT, 0.0, 0.0), (1.05 * R, 5 * R, -V_IMPACT, 0.0, 0.0)]
    t, vx, vz, wy = run_case(engine, run_dir, pair, g=0.0, t_run=2e-3)
    return {"rebound_ratio": -vx[-1] / V_IMPACT}  # symmetric: atom 1's speed ratio is the relative one


def sliding(engine, run_dir):
    t, vx, vz, wy = run_case(engine, run_dir, [(0.0, R - STATIC_OVERLAP, V0, 0.0, 0.0)], t_run=3 * T_ROLL, mur=0.0)
    half = np.argmin(np.abs(t - 0.5 * T_ROLL))
    return {"v_half": float(vx[half]), "t_half": float(t[half]), "v_end": vx[-1], "wR_end": wy[-1] * R}


def rolling(engine, run_dir):
    start = [(0.0, R - STATIC_OVERLAP, V0, 0.0, V0 / R)]
    t, vx, vz, wy = run_case(engine, run_dir, start, t_run=0.03)
    late = t > 0.005
    return {"dw_dt": np.polyfit(t[late], wy[late], 1)[0], "dv_dt": np.polyfit(t[late], vx[late], 1)[0]}


def test_every_lammps_deck_takes_its_contacts_from_granular_model_in():
    """The pair style, its coefficients and every wall's contact model are written in one file."""
    for name in ("shear_settle.in", "shear_cell.in", "collapse.in"):
        text = engines.deck_path(name).read_text()
        assert "include         ${inputs}/granular_model.in" in text, name
        assert not re.search(r"^\s*pair_(style|coeff)", text, flags=re.M), name
        walls = re.findall(r"wall/gran\s+(\S+)", text)
        assert walls and set(walls) == {"${wallcontact}"}, (name, walls)


CASES = {"impact_on_wall": impact_on_wall, "impact_on_sphere": impact_on_sphere, "sliding": sliding, "rolling": rolling}
ENGINES = [pytest.param(name, marks=getattr(pytest.mark, name)) for name in engines.ENGINES]


@pytest.fixture(scope="module")
def measure(tmp_path_factory):
    """measure(engine, case): the case's numbers, each case run once per engine in this module."""
    done = {}

    def get(engine, case):
        if (engine, case) not in done:
            done[engine, case] = CASES[case](engine, tmp_path_factory.mktemp(f"{engine}_{case}"))
        return done[engine, case]

    return get


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("case", ["impact_on_wall", "impact_on_sphere"])
def test_impact_rebounds_at_the_restitution(measure, engine, case):
    assert measure(engine, case)["rebound_ratio"] == pytest.approx(MAT.restitution, rel=0.01)


@pytest.mark.parametrize("engine", ENGINES)
def test_a_sliding_sphere_ends_rolling_at_five_sevenths_of_its_speed(measure, engine):
    m = measure(engine, "sliding")
    assert m["v_half"] == pytest.approx(V0 - MAT.wall_friction * G * m["t_half"], rel=0.01)  # Coulomb sliding
    assert m["v_end"] == pytest.approx(5.0 / 7.0 * V0, rel=0.01)
    assert m["wR_end"] == pytest.approx(m["v_end"], rel=0.01)  # rolling without slip


@pytest.mark.parametrize("engine", ENGINES)
def test_rolling_resistance_decelerates_at_the_sds_limit_torque(measure, engine):
    m = measure(engine, "rolling")
    assert m["dw_dt"] == pytest.approx(-5.0 * MAT.rolling_friction * G / (7.0 * R), rel=0.02)
    assert m["dv_dt"] == pytest.approx(-5.0 / 7.0 * MAT.rolling_friction * G, rel=0.02)


@pytest.mark.lammps
@pytest.mark.liggghts
@pytest.mark.parametrize("case", list(CASES))
def test_the_engines_agree(measure, case):
    lammps, liggghts = measure("lammps", case), measure("liggghts", case)
    for key, value in lammps.items():
        if key != "t_half":
            assert liggghts[key] == pytest.approx(value, rel=0.01), key
