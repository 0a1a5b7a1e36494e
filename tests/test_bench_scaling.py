"""The bench's scaling and depth sections: their structure and the invariants that hold whatever the
physics (one row per requested size, every particle integrated at every step, memory per particle
that does not grow with size, a layer count that multiplies the particles), on small cases in child
processes. No timing is asserted: timings belong to a quiet machine."""

import math

import pytest

from hybridgran.bench.depth import depth_resolution
from hybridgran.bench.runs import ERROR_KEYS
from hybridgran.bench.scaling import BYTES_TARGET, SCALING_COST_RATIO, sph_scaling, targets
from hybridgran.bench.specs import QUIET, SUITES, WARM_UP_BED
from hybridgran.bench.tables import readme_table


def test_suites_scale_to_a_million_and_resolve_the_depth_in_full_only():
    assert SUITES["quick"].scaling_counts == (10_000, 100_000) and not SUITES["quick"].depth_layers
    full = SUITES["full"]
    assert max(full.scaling_counts) == 1_000_000 and min(full.scaling_counts) == 10_000
    assert full.depth_layers == (3, 5, 7)


def _row(dim, n, ns, nbytes, awake=True):
    return {"dimension": dim, "target_n_particles": n, "ns_per_particle_step": ns, "bytes_per_particle": nbytes,
            "all_awake": awake, "threads": 2, "table_build_ns_per_particle": ns / 4}  # fmt: skip


def test_targets_compare_the_largest_size_with_the_smallest():
    t = targets([_row(2, 10_000, 400.0, 900.0), _row(2, 100_000, 500.0, 800.0), _row(2, 1_000_000, 640.0, 700.0)])
    assert t["cost_ratio_largest_over_smallest"] == pytest.approx(1.6) and t["meets_cost_target"] is False
    assert t["largest_bytes_per_particle"] == 900.0 and t["meets_bytes_target"] is True
    t = targets([_row(3, 10_000, 1000.0, 2100.0), _row(3, 100_000, 1400.0, 1500.0)])
    assert t["cost_ratio_target"] == SCALING_COST_RATIO and t["meets_cost_target"] is True
    assert t["bytes_per_particle_target"] == BYTES_TARGET[3] and t["meets_bytes_target"] is False
    failed = {"dimension": 2, "target_n_particles": 10, "ns_per_particle_step": None, "bytes_per_particle": None}
    for rows in ([failed, _row(2, 100_000, 500.0, 800.0)], [_row(2, 10_000, 400.0, 900.0), failed]):
        t = targets(rows)  # a size that did not run: no check, rather than one over the sizes left
        assert t["cost_ratio_largest_over_smallest"] is None and t["meets_cost_target"] is None
        assert t["meets_bytes_target"] is None and t["all_awake"] is None


def test_scaling_rows_for_each_size_all_awake_and_memory_per_particle_flat(tmp_path):
    counts = (2_000, 8_000)
    out = sph_scaling("one-sided", QUIET, counts, tmp_path, timeout_s=300, dimensions=(2,))
    rows = out["rows"]
    assert [(r["dimension"], r["target_n_particles"]) for r in rows] == [(2, n) for n in counts]
    for r in rows:
        assert r["reason"] == "", r["reason"]
        assert abs(r["n_particles"] - r["target_n_particles"]) < 0.1 * r["target_n_particles"]
        # the bed collapses (walls removed) and nobody sleeps: each particle integrated at each step
        assert r["all_awake"] is True and r["max_speed_mps"] > 0
        assert r["n_steps"] > 0 and r["ns_per_particle_step"] <= r["mean_ns_per_particle_step"]
        assert r["table_build_ns_per_particle"] > 0
        # the arrays alive at the end are within the measured peak
        assert r["table_bytes_per_particle"] + r["particle_array_bytes_per_particle"] <= 1.05 * r["bytes_per_particle"]
        # the table holds at least a row of the capacity's int32 entries per particle
        assert r["table_bytes_per_particle"] >= 4 * r["table_capacity"]
    small, big = rows
    # a bigger bed costs no more memory per particle (fewer walls per particle, no table that grows)
    assert big["bytes_per_particle"] <= 1.1 * small["bytes_per_particle"]
    (t,) = out["targets"]
    assert t["cost_ratio_largest_over_smallest"] == big["ns_per_particle_step"] / small["ns_per_particle_step"]
    assert t["all_awake"] is True


TINY_3D = {**QUIET, **WARM_UP_BED, "sph.t_end_s": 0.05, "physics.settle_time_s": 0.01}


def test_depth_section_on_a_tiny_bed(tmp_path):
    out = depth_resolution("one-sided", TINY_3D, (3, 4), tmp_path, timeout_s=300, spread_repeats=1)
    ref, four = out["rows"]
    assert out["reference_layers"] == 3 and out["warm_up_wall_time_s"] > 0
    # the spread: the 3-layer run against itself from a start perturbed by 1e-3 spacings
    assert all(0 <= out["reference_spread"][k] < 0.5 for k in ("err_runout_rel", "err_height_rel"))
    assert four["within_reference_spread"] == all(four[k] <= out["reference_spread"][k] for k in ERROR_KEYS)
    assert ref["status"] == four["status"] == "ok", (ref["reason"], four["reason"])
    # the same in-plane lattice: the particles scale with the layers
    assert four["n_particles"] * 3 == ref["n_particles"] * 4
    assert all(k not in ref for k in ERROR_KEYS)
    for key in ERROR_KEYS:
        assert four[key] is not None and math.isfinite(four[key]) and four[key] >= 0
    assert four["wall_time_over_reference"] == pytest.approx(four["wall_time_s"] / ref["wall_time_s"])
    assert ref["peak_rss_bytes"] > 0 and four["peak_rss_over_reference"] > 0
    table = readme_table(_bench(depth=out))
    assert "4 layers across the channel against 3" in table


def _bench(**sections):
    machine = {"cpu_count": 2, "cpu_model": "x", "load_average": [0.1]}
    return {"suite": "full", "metadata": {"machine": machine, "date": "d"}, "rows": [], **sections}


def test_readme_table_has_a_cost_and_a_memory_row_per_dimension():
    rows = [_row(2, 10_000, 400.0, 900.0), _row(2, 100_000, 420.0, 800.0), _row(3, 10_000, 1400.0, 1500.0)]
    section = {"rows": rows, "targets": [targets(rows[:2]), targets(rows[2:])]}
    table = readme_table(_bench(scaling=section))
    assert "SPH cost against size (2-D" in table and "400 / 420; 1.05 x | <= 1.5 x" in table
    assert "(quasi-3-D) at 1e+04 particles | 1500 B | <= 2,000 B" in table
