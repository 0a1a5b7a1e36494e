"""The coarse-grained packing fraction of the DEM collapse: the depth-averaged grid of each frame
(:func:`packing_grid`), its value at the grains (:func:`sample_grid`), and the grids written to
packing_grid.npz and packing_grid.png."""

import functools

import numpy as np

from hybridgran.column.output import PACKING_COLORMAP, PACKING_RANGE
from hybridgran.io.figures import save_png, stacked_panels
from hybridgran.io.files import atomic_path

GRID_CELL_DIAMETERS = 0.5  # packing grid spacing, grain diameters
GRID_KERNEL_DIAMETERS = 1.0  # Gaussian coarse-graining width (standard deviation), diameters


def packing_grid(x, z, radius, depth_m, x_range, cell_m, kernel_m, z_max=None):
    """Depth-averaged packing fraction on a regular x-z grid: grain volumes binned in cells of
    ``cell_m`` (divided by cell area x depth), smoothed by a Gaussian of standard deviation
    ``kernel_m`` and renormalised by the smoothed indicator of the grid, so the floor and end walls
    (the grid's edges) do not dilute it (coarse-graining, Weinhart et al. 2012, Granul. Matter 14).

    x, z, radius: (N,) m. Returns (x centres (nx,), z centres (nz,), phi (nx, nz))."""
    from scipy.ndimage import gaussian_filter

    top = float(np.max(z + radius)) if len(z) else cell_m
    z_max = z_max or top + 4.0 * kernel_m
    x_edges = np.arange(x_range[0], x_range[1] + cell_m, cell_m)
    z_edges = np.arange(0.0, z_max + cell_m, cell_m)
    volume = 4.0 / 3.0 * np.pi * radius**3
    binned, _, _ = np.histogram2d(x, z, bins=[x_edges, z_edges], weights=volume)
    raw = binned / (cell_m * cell_m * depth_m)
    sigma = kernel_m / cell_m
    phi = gaussian_filter(raw, sigma, mode="constant") / _grid_norm(raw.shape, sigma)
    return 0.5 * (x_edges[1:] + x_edges[:-1]), 0.5 * (z_edges[1:] + z_edges[:-1]), phi


@functools.lru_cache(maxsize=4)
def _grid_norm(shape, sigma):
    """The smoothed indicator of a grid (the same for every frame of a run: computed once)."""
    from scipy.ndimage import gaussian_filter

    norm = gaussian_filter(np.ones(shape), sigma, mode="constant")
    norm.flags.writeable = False
    return norm


def sample_grid(xc, zc, phi, x, z):
    """phi at the points (x, z): the value of the nearest grid centre."""
    ix = np.clip(np.round((x - xc[0]) / (xc[1] - xc[0])).astype(int), 0, len(xc) - 1)
    iz = np.clip(np.round((z - zc[0]) / (zc[1] - zc[0])).astype(int), 0, len(zc) - 1)
    return phi[ix, iz]


def write_grids(path, recorder, grids, xc, zc):
    """packing_grid.npz (at ``path``): the coarse-grained maps at the map times and the last; returns their times."""
    times = sorted(grids)
    pick = sorted(
        {min(times, key=lambda t: abs(t - m)) for m in recorder.map_times_s if m <= times[-1] * 1.5} | {times[-1]}
    )
    arrays = {"x_m": xc, "z_m": zc, "times_s": np.array(pick)}
    arrays.update({f"phi_{i}": grids[t] for i, t in enumerate(pick)})
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(fh, **arrays)
    return pick


def plot_grids(path, grids, pick, xc, zc, summary):
    """packing_grid.png (at ``path``): the maps of packing_grid.npz; returns its path."""
    fig, axes, cax = stacked_panels(len(pick), (xc[-1] - xc[0]) / max(zc[-1], 1e-12))
    for ax, t in zip(axes, pick):
        im = ax.imshow(
            grids[t].T,
            origin="lower",
            extent=(xc[0] * 1e3, xc[-1] * 1e3, zc[0] * 1e3, zc[-1] * 1e3),
            cmap=PACKING_COLORMAP,
            vmin=PACKING_RANGE[0],
            vmax=PACKING_RANGE[1],
            aspect="equal",
        )
        ax.set_title(
            f"{summary['engine']}  t = {t:.3f} s  ({summary['n_particles']} grains of "
            f"{summary['grain_diameter_m'] * 1e3:.2g} mm)",
            fontsize=8,
        )
        ax.set_ylabel("z (mm)")
        ax.set_ylim(0, zc[-1] * 1e3)
    axes[-1].set_xlabel("x (mm)")
    fig.colorbar(im, cax=cax, label="packing fraction (coarse-grained)", extend="both")
    return save_png(fig, path, dpi=120)
