"""Outputs of a collapse run, engine-neutral: the SPH solver and the DEM cross-check both hand it
particle positions (and whatever per-particle fields they have) at each output time, and it writes
the same files by the same definitions (:mod:`hybridgran.column.deposit`):

* ``profiles.csv``  time_s, x_m, height_m: the free-surface profile h(x) at each output time, x
  from the wall that stays (one-sided) or from the centre line (two-sided: both halves folded onto
  |x| and combined by the larger height per bin);
* ``collapse.pvd`` + ``frames/frame_NNNNN.vtu``: a ParaView time series of the particles (VTU,
  vertex cells, :mod:`hybridgran.io.vtu`; ``meshio.read`` reads them too). Point arrays carry their unit in their name
  (:data:`VTU_FIELDS`): ``id`` (int64, the same particle in every frame), ``velocity_mps``,
  ``packing_fraction``, the stress components ``stress_xx_Pa`` .. ``stress_zx_Pa``, the strain
  components ``strain_xx`` .. ``strain_zz`` and engineering shear strains ``gamma_xy`` .. ``gamma_zx``,
  ``radius_m`` (DEM), ``asleep`` (uint8 0/1). Stresses and strains are **compressive positive**
  (soil mechanics), the opposite of LAMMPS and ParaView's tension-positive convention. Field data:
  ``TimeValue`` (s, which ParaView reads as the frame's time) and ``compressive_stress_positive`` = 1.
  The .pvd and .vtu files state the units and the convention in a comment. Frames are raw binary by default
  (``output.vtu_compression`` = zlib or lzma compresses them; its cost is in docs/measurements.md);
* ``packing_maps.png`` (paper Fig. 3: packing fraction at 0.01 s, 0.05 s and later, on the fixed
  colour scale :data:`PACKING_RANGE`) and ``profiles.png`` (Fig. 4: h(x) over time);
* ``energy.csv``  time_s, kinetic_energy_J, released_potential_energy_J: the energies behind the
  at-rest verdict (kinetic below 1e-4 of the potential energy released), where the engine gives them;
* ``summary.json``: the engine's metadata plus the deposit measures of the last frame.

Positions are (N, 2) as (x, z) or (N, 3) as (x, y, z), z up from the floor, metres.
"""

import math
from dataclasses import asdict
from pathlib import Path

import numpy as np

from hybridgran.column.deposit import free_surface_profile, measure_deposit
from hybridgran.io.figures import pyplot, render, save_png, stacked_panels
from hybridgran.io.files import atomic_path, write_csv, write_json
from hybridgran.io.vtu import write_vtu

# colour scale of every packing-fraction map (SPH and DEM): from the SPH's density floor (PHI_MIN in
# hybridgran/sph/kernels/constitutive.py, the loosest a particle gets) to above random close packing (0.64)
PACKING_RANGE = (0.2, 0.65)
PACKING_COLORMAP = "viridis"
FRAMES = "frames"  # the folder of the VTU frames
PRODUCTS = ("summary.json", "profiles.csv", "energy.csv", "collapse.pvd", FRAMES, "packing_maps.png", "profiles.png")
MAP_TIMES_S = (0.01, 0.05, 0.1, 0.2, 0.4)  # Fig. 3's 0.01 s and 0.05 s, then later; plus the last frame
TENSOR_ORDER = ("xx", "yy", "zz", "xy", "yz", "zx")  # of the 6-vectors (hybridgran/constitutive/lawfile.py)
STRESS_NAMES = tuple(f"stress_{c}_Pa" for c in TENSOR_ORDER)
STRAIN_NAMES = ("strain_xx", "strain_yy", "strain_zz", "gamma_xy", "gamma_yz", "gamma_zx")
VTU_FIELDS = {
    "id": "particle id, the same particle in every frame",
    "velocity_mps": "velocity (m/s)",
    "packing_fraction": "solid volume fraction (-)",
    **{name: "stress component (Pa), compressive positive" for name in STRESS_NAMES},
    **{name: "normal strain (-), compressive positive" for name in STRAIN_NAMES[:3]},
    **{name: "engineering shear strain (-), compressive positive convention" for name in STRAIN_NAMES[3:]},
    "accumulated_shear_strain": "accumulated scalar shear strain (-)",
    "radius_m": "grain radius (m)",
    "asleep": "1 where the particle is asleep (not stepped), else 0",
}
VTU_COMPRESSION = ("none", "zlib", "lzma")


def _xz(positions):
    positions = np.asarray(positions, float)
    if positions.ndim != 2 or positions.shape[1] not in (2, 3):
        raise ValueError(f"positions must be (N, 2) or (N, 3), got {positions.shape}")
    return (positions[:, 0], positions[:, 1]) if positions.shape[1] == 2 else (positions[:, 0], positions[:, 2])


def _as3(vectors):
    vectors = np.asarray(vectors, float)
    if vectors.shape[1] == 3:
        return vectors
    return np.column_stack([vectors[:, 0], np.zeros(len(vectors)), vectors[:, 1]])


def surface_profile(geometry, positions, top_offset):
    """(x centres, h) of the particles' free surface; top = z + top_offset (spacing/2 or radius)."""
    x, z = _xz(positions)
    return free_surface_profile(geometry.distance(x), z + top_offset, geometry.bin_width_m)


def half_profiles(geometry, positions, top_offset, x_max):
    """Two-sided: (x centres, h of the -x half, h of the +x half) on the same bins (symmetry checks)."""
    x, z = _xz(positions)
    d = x - geometry.origin_x_m
    top = z + top_offset
    xc, h_minus = free_surface_profile(-d[d < 0], top[d < 0], geometry.bin_width_m, x_max)
    _, h_plus = free_surface_profile(d[d >= 0], top[d >= 0], geometry.bin_width_m, x_max)
    return xc, h_minus, h_plus


class CollapseRecorder:
    """Collects output frames of one run and writes the files of the module docstring."""

    def __init__(
        self,
        out_dir,
        geometry,
        *,
        engine,
        vtu=True,
        figures=True,
        map_times_s=MAP_TIMES_S,
        vtu_compression="none",
        claim=None,
    ):
        """``claim(name)``: the path to write the output ``name`` to, listed first as the run's own
        (:meth:`hybridgran.io.runfiles.RunFiles.claim`); default ``out_dir / name``."""
        self.out_dir = Path(out_dir)
        self.claim = claim or (lambda name: self.out_dir / name)
        self.geometry = geometry
        self.engine = engine
        self.vtu = vtu
        self.vtu_compression = None if vtu_compression == "none" else vtu_compression
        self.figures = figures
        self.map_times_s = tuple(map_times_s)
        self.rows = {"time_s": [], "x_m": [], "height_m": []}
        self.energy = {"time_s": [], "kinetic_energy_J": [], "released_potential_energy_J": []}
        self.pvd = []  # (time, relative file)
        self.maps = {}  # nominal map time -> (time, x, z, packing)
        self.last = None  # (time, x, z, top, packing)
        self.n_frames = 0

    # --- frames -----------------------------------------------------------------------------
    def add_frame(
        self,
        time_s,
        positions,
        top_offset,
        *,
        ids=None,
        velocity=None,
        packing=None,
        stress=None,
        strain=None,
        point_data=None,
    ):
        """Record one output time. Arrays are per particle (``ids``: integer particle ids, default 0..N-1;
        ``stress``, ``strain``: (N, 6) in :data:`TENSOR_ORDER`); ``point_data`` adds named extra fields
        (of :data:`VTU_FIELDS`), kept in their dtype (integer and 0/1 flags stay integers)."""
        time_s = float(time_s)
        x, z = _xz(positions)
        top_offset = np.broadcast_to(np.asarray(top_offset, float), x.shape)
        xc, h = free_surface_profile(self.geometry.distance(x), z + top_offset, self.geometry.bin_width_m)
        self.rows["time_s"].extend([time_s] * len(xc))
        self.rows["x_m"].extend(xc.tolist())
        self.rows["height_m"].extend(h.tolist())
        fields = {"id": np.arange(len(x), dtype=np.int64) if ids is None else np.asarray(ids, np.int64)}
        if velocity is not None:
            fields["velocity_mps"] = _as3(velocity)
        if packing is not None:
            fields["packing_fraction"] = np.asarray(packing, float)
        for names, tensor in ((STRESS_NAMES, stress), (STRAIN_NAMES, strain)):
            if tensor is not None:
                fields.update(zip(names, np.asarray(tensor, float).T))
        for name, values in (point_data or {}).items():
            values = np.asarray(values)
            fields[name] = values.astype(np.uint8) if values.dtype == bool else values
        for name, arr in fields.items():
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"frame at t = {time_s} s: field {name!r} is not finite")
        if self.vtu:
            self._write_vtu(time_s, positions, fields)
        pk = fields.get("packing_fraction")
        for nominal in self.map_times_s:
            have = self.maps.get(nominal)
            if abs(time_s - nominal) < min(abs(have[0] - nominal) if have else math.inf, 0.25 * nominal + 1e-12):
                self.maps[nominal] = (time_s, x.copy(), z.copy(), None if pk is None else pk.copy())
        self.last = (time_s, x.copy(), z.copy(), np.array(top_offset), None if pk is None else pk.copy())
        self.n_frames += 1

    def add_energy(self, time_s, kinetic_energy_J, released_potential_J):
        """Record the kinetic and the released potential energy at one time (J, per unit of the
        engine's depth as it defines the energies: both are for the whole channel depth)."""
        for key, value in zip(self.energy, (time_s, kinetic_energy_J, released_potential_J)):
            self.energy[key].append(float(value))

    def _write_vtu(self, time_s, positions, fields):
        points = np.asarray(positions, float)
        if points.shape[1] == 2:
            points = np.column_stack([points[:, 0], np.zeros(len(points)), points[:, 1]])
        name = f"{FRAMES}/frame_{self.n_frames:05d}.vtu"
        field_data = {"TimeValue": np.array([time_s]), "compressive_stress_positive": np.array([1], np.uint8)}
        with atomic_path(self.claim(name)) as tmp:
            write_vtu(tmp, points, fields, field_data, comment=self._legend(), compression=self.vtu_compression)
        self.pvd.append((time_s, name))
        self._write_pvd()

    def _write_pvd(self):
        lines = ['<?xml version="1.0"?>', f"<!-- {self._legend()} -->", '<VTKFile type="Collection" version="0.1">']
        lines.append("  <Collection>")
        lines += [f'    <DataSet timestep="{t!r}" part="0" file="{f}"/>' for t, f in self.pvd]
        lines += ["  </Collection>", "</VTKFile>", ""]
        with atomic_path(self.claim("collapse.pvd")) as tmp:
            tmp.write_text("\n".join(lines))

    @staticmethod
    def _legend():
        return (
            "hybridgran particle frames. Units in the array names (_Pa, _mps, _m; others dimensionless). "
            "Stresses and strains are compressive positive (soil mechanics), the opposite of LAMMPS and "
            "ParaView; gamma_* are engineering shear strains. id: the same particle in every frame."
        )

    # --- results ----------------------------------------------------------------------------
    def deposit(self):
        """Deposit measures of the last frame (dict; NaN-free where defined)."""
        if self.last is None:
            raise ValueError("no frame recorded")
        _, x, z, top, _ = self.last
        g = self.geometry
        dep = measure_deposit(g.distance(x), z + top, g.bin_width_m, g.initial_height_m)
        out = dep.as_dict()
        out["normalised_runout"] = (dep.runout_m - g.initial_width_m) / g.initial_width_m
        out["normalised_final_height"] = dep.final_height_m / g.initial_width_m
        if g.kind == "two-sided":
            x_max = float(np.max(np.abs(x - g.origin_x_m))) + g.bin_width_m
            for side, sel in (("minus", x < g.origin_x_m), ("plus", x >= g.origin_x_m)):
                d = measure_deposit(np.abs(x[sel] - g.origin_x_m), (z + top)[sel], g.bin_width_m, g.initial_height_m)
                out[f"runout_{side}_m"] = d.runout_m
                out[f"angle_of_repose_{side}_deg"] = d.angle_of_repose_deg
            xc, hm, hp = half_profiles(g, np.column_stack([x, z]), top, x_max)
            out["symmetry_max_height_difference_m"] = float(np.max(np.abs(hm - hp)))
        return out

    def write_profiles(self):
        return write_csv(self.claim("profiles.csv"), self.rows)

    def finish(self, summary, extra_figures=(), figures=True):
        """Write profiles.csv, figures and summary.json (the engine's ``summary`` + deposit + geometry).
        ``extra_figures``: the engine's own figure jobs (see :func:`hybridgran.io.figures.render`),
        drawn beside the recorder's; ``figures=False``: none (the partial results at a checkpoint)."""
        self.write_profiles()
        if self.energy["time_s"]:
            write_csv(self.claim("energy.csv"), self.energy)
        data = dict(summary)
        data.setdefault("engine", self.engine)
        if self.last is not None:
            data.update(self.deposit())
        g = self.geometry
        data.setdefault("initial_width_m", g.initial_width_m)
        data.setdefault("initial_height_m", g.initial_height_m)
        data["aspect_ratio"] = g.aspect_ratio
        data["geometry"] = asdict(g)
        data["n_frames"] = self.n_frames
        jobs = (self.figure_jobs() if self.figures and self.last is not None else []) + list(extra_figures)
        jobs = jobs if figures else []
        if jobs:
            data["figures"] = [Path(p).name for p in render(jobs)]
        write_json(self.claim("summary.json"), data)
        return data

    def figure_jobs(self):
        """No-argument callables that draw packing_maps.png (the map times and the last frame) and
        profiles.png, each returning its path (for :func:`hybridgran.io.figures.render`). Their names are
        claimed here, in this process: render may draw them in forked workers."""
        frames = [self.maps[t] for t in sorted(self.maps)]
        if self.last is not None and (not frames or frames[-1][0] < self.last[0]):
            t, x, z, _, pk = self.last
            frames.append((t, x, z, pk))
        frames = [f for f in frames if f[3] is not None]
        jobs = [(lambda: self._plot_packing_maps(frames), "packing_maps.png")] if frames else []
        if self.rows["time_s"]:
            jobs.append((self._plot_profiles, "profiles.png"))
        for _, name in jobs:
            self.claim(name)
        return [job for job, _ in jobs]

    def _plot_packing_maps(self, frames):
        x_all = np.concatenate([x for _, x, _, _ in frames])
        z_all = np.concatenate([z for _, _, z, _ in frames])
        aspect = np.ptp(x_all) / max(np.ptp(z_all), 1e-12) if len(x_all) else None
        fig, axes, cax = stacked_panels(len(frames), aspect)
        for ax, (t, x, z, pk) in zip(axes, frames):
            sc = ax.scatter(
                x * 1e3,
                z * 1e3,
                c=pk,
                s=4,
                cmap=PACKING_COLORMAP,
                vmin=PACKING_RANGE[0],
                vmax=PACKING_RANGE[1],
                linewidths=0,
            )
            ax.set_aspect("equal")
            ax.set_ylabel("z (mm)")
            ax.set_title(f"t = {t:.3f} s", fontsize=9)
        axes[-1].set_xlabel("x (mm)")
        fig.colorbar(sc, cax=cax, label="packing fraction", extend="both")
        return save_png(fig, self.claim("packing_maps.png"), dpi=120)

    def _plot_profiles(self):
        plt = pyplot()
        g = self.geometry
        times = np.array(self.rows["time_s"])
        fig, ax = plt.subplots(figsize=(7, 3.2))
        uniq = np.unique(times)
        pick = uniq[np.unique(np.linspace(0, len(uniq) - 1, min(len(uniq), 8)).round().astype(int))]
        xs = np.array(self.rows["x_m"])
        hs = np.array(self.rows["height_m"])
        for t in pick:
            sel = times == t
            ax.plot(xs[sel] * 1e3, hs[sel] * 1e3, lw=1.2, label=f"{t:.2f} s")
        ax.plot(
            [0, g.initial_width_m * 1e3, g.initial_width_m * 1e3],
            [g.initial_height_m * 1e3] * 2 + [0],
            "k:",
            lw=0.8,
            label="initial",
        )
        ax.set_xlabel("x from the wall" if g.kind != "two-sided" else "|x| from the centre line")
        ax.set_xlabel(ax.get_xlabel() + " (mm)")
        ax.set_ylabel("height (mm)")
        ax.set_aspect("equal")
        ax.legend(fontsize=7, ncol=3)
        return save_png(fig, self.claim("profiles.png"), dpi=120, tight=True)  # equal aspect: crop the margins

    # --- checkpoints --------------------------------------------------------------------------
    def state(self):
        """The recorded frames as plain lists and arrays, for a checkpoint (:mod:`hybridgran.io.checkpoint`)."""
        maps = {str(k): [v[0], v[1], v[2], v[3]] for k, v in self.maps.items()}
        return {
            "rows": self.rows,
            "energy": self.energy,
            "pvd": self.pvd,
            "maps": maps,
            "last": self.last,
            "n_frames": self.n_frames,
        }

    def restore(self, state):
        self.rows = {k: list(v) for k, v in state["rows"].items()}
        self.energy = {k: list(v) for k, v in state["energy"].items()}
        self.pvd = [tuple(p) for p in state["pvd"]]
        self.maps = {float(k): tuple(v) for k, v in state["maps"].items()}
        self.last = None if state["last"] is None else tuple(state["last"])
        self.n_frames = int(state["n_frames"])
