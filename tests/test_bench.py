"""The benchmark: its pieces on hand-built inputs, and ``hybridgran bench --suite quick`` run once
(module fixture) for well-formed output. No timing is asserted: timings belong to a quiet machine."""

import json
import math
import struct
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hybridgran.bench.context import ROW_FIELDS, Context
from hybridgran.bench.runs import (
    ERROR_KEYS,
    REPEAT_STUDY,
    RunResult,
    deposit_errors,
    non_finite_outputs,
    observed_order,
)
from hybridgran.bench.stability import CLASSES, Case, classify, scaled_law, stability_margin
from hybridgran.bench.suite import SECTIONS, SUITES, run_bench
from hybridgran.errors import InputError
from hybridgran.io.files import read_csv, write_csv


# ---- pieces ------------------------------------------------------------------------------------
def test_observed_order_recovers_the_exponent():
    dx = np.array([4e-3, 2e-3, 1e-3])
    p, n, why = observed_order(dx, 3.0 * dx**2)
    assert n == 3 and why == ""
    assert p == pytest.approx(2.0, abs=1e-9)


def test_observed_order_needs_two_nonzero_errors():
    p, n, why = observed_order([2e-3, 1e-3], [0.0, None])
    assert p is None and n == 0 and "fewer than two" in why


def _result(label, runout, height, angle, x, h, status="ok"):
    summary = {
        "runout_m": runout,
        "final_height_m": height,
        "angle_of_repose_deg": angle,
        "initial_height_m": 0.015,
        "initial_width_m": 0.02,
        "n_particles": 10,
        "n_steps": 5,
    }
    return RunResult(label, None, status, 1.0, summary=summary, profile=(np.asarray(x), np.asarray(h)))


def test_deposit_errors_by_hand():
    x = np.linspace(0.0, 0.03, 7)
    ref = _result("ref", 0.030, 0.010, 25.0, x, np.full(7, 0.010))
    run = _result("run", 0.033, 0.011, 27.5, x, np.full(7, 0.0115))
    errors, reasons = deposit_errors(run, ref)
    assert errors["err_runout_rel"] == pytest.approx(0.1)
    assert errors["err_height_rel"] == pytest.approx(0.1)
    assert errors["err_angle_deg"] == pytest.approx(2.5)
    assert errors["err_profile_l2"] == pytest.approx(0.0015 / 0.015)  # a constant offset gives delta / H0
    assert reasons == {}


def test_deposit_errors_are_null_with_a_reason_when_a_run_failed():
    x = np.linspace(0.0, 0.03, 7)
    ref = _result("ref", 0.030, 0.010, 25.0, x, np.full(7, 0.010))
    bad = _result("bad", None, None, None, x, x, status="failed")
    errors, reasons = deposit_errors(bad, ref)
    assert all(errors[k] is None for k in ERROR_KEYS)
    assert all("failed" in reasons[k] for k in ERROR_KEYS)


def test_classify_nan_in_an_output_is_a_crash(tmp_path):
    write_csv(tmp_path / "profiles.csv", {"time_s": [0.0, 0.1], "x_m": [0.0, 0.01], "height_m": [0.01, float("nan")]})
    case = Case("c", {}, params={"dt_factor": 0.3})
    result = RunResult(
        "c",
        tmp_path,
        "ok",
        1.0,
        summary={"n_particles": 4, "n_steps": 3, "runout_m": 0.01, "final_height_m": 0.01},
        profile=(np.zeros(2), np.zeros(2)),
    )
    assert non_finite_outputs(tmp_path) == ["profiles.csv:height_m"]
    row = classify(case, result)
    assert row["status"] == "crashed" and "non-finite" in row["reason"]


@pytest.mark.parametrize(
    "status, expected", [("unstable-diagnosed", "unstable-diagnosed"), ("timeout", "crashed"), ("failed", "crashed")]
)
def test_classify_by_how_the_run_ended(tmp_path, status, expected):
    row = classify(Case("c", {}, params={"dt_factor": 1.0}), RunResult("c", tmp_path, status, 1.0, message="x"))
    assert row["status"] == expected


def test_stability_margin():
    def row(dt, status, spacing=1e-3):
        return {
            "dt_factor": dt,
            "status": status,
            "spacing_m": spacing,
            "aspect_ratio": 1.0,
            "initial_packing": 0.6,
            "law_stiffness": 1.0,
            "long_run": False,
            "disorder": 0.0,
        }

    rows = [
        row(0.3, "stable"),
        row(1.0, "stable"),
        row(3.0, "unstable-diagnosed"),
        row(0.3, "stable", 2e-3),
        row(1.0, "crashed", 2e-3),
        row(3.0, "stable", 2e-3),
    ]
    margin, censored, per_group, why = stability_margin(rows, 0.3)
    assert margin == pytest.approx(1.0) and not censored and why == ""
    margin, censored, _, _ = stability_margin([row(0.3, "stable"), row(1.0, "stable")], 0.3)
    assert margin == pytest.approx(1.0 / 0.3) and censored
    margin, _, _, why = stability_margin([row(0.3, "crashed")], 0.3)
    assert margin is None and why


def test_scaled_law_scales_the_stiffness_terms_only(tmp_path):
    from hybridgran.constitutive.lawfile import Law

    base = Law.load()
    scaled = Law.load(scaled_law(4.0, tmp_path / "law.json"))
    e = np.array([1e-3])
    rho = [float(np.mean(base.valid_density_range))]
    a0, a1 = base.coefficients(e, e, rho), scaled.coefficients(e, e, rho)
    np.testing.assert_allclose(a1[0, :3], 4.0 * a0[0, :3])
    np.testing.assert_allclose(a1[0, 3:], a0[0, 3:])


def test_law_change_is_zero_for_the_same_law_and_the_factor_for_a_scaled_one(tmp_path):
    from hybridgran.bench.convergence import law_change
    from hybridgran.constitutive.lawfile import default_law_path

    same = law_change(default_law_path(), default_law_path())
    assert all(v == 0.0 for v in same.values() if v is not None)
    changed = law_change(default_law_path(), scaled_law(2.0, tmp_path / "law.json"))
    assert changed["err_A1_rel"] == pytest.approx(1.0) and changed["err_A4_rel"] == pytest.approx(0.0)


def test_unknown_suite_and_section_are_input_errors(tmp_path):
    with pytest.raises(InputError, match="--suite"):
        run_bench("huge", tmp_path)
    with pytest.raises(InputError, match="--only"):
        run_bench("smoke", tmp_path, only=("nonsense",))
    with pytest.raises(InputError, match="--dem-reference"):
        run_bench("smoke", tmp_path, dem_reference=tmp_path / "missing")


def test_synthetic_dump_series_is_read_by_the_post_processor(tmp_path):
    from hybridgran.bench.memory import write_dump_series
    from hybridgran.dem.cellstate import Cell
    from hybridgran.dem.postprocess import postprocess_dumps

    atoms, contacts, box = write_dump_series(tmp_path, n_frames=3, n_atoms=40)
    summary = postprocess_dumps(atoms, contacts, Cell(box[:, 0], box[:, 1]), tmp_path / "post", dt=1e-6, progress=False)
    assert summary["n_frames"] == 3
    states = read_csv(tmp_path / "post" / "cell_states.csv")
    assert np.all(states["szz_Pa"] > 0)  # repulsive contacts: compressive positive


def _running(pid):
    """Whether process pid exists and is not a zombie (Linux /proc)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return False


def test_a_child_past_its_timeout_is_killed_with_its_process_group(tmp_path):
    from hybridgran.bench.runs import run_child

    # the child starts a grandchild in its own group; both must be gone when run_child returns
    pid_file = tmp_path / "grandchild.pid"
    script = (
        "import subprocess, sys, time; "
        "g = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)']); "
        f"open({str(pid_file)!r}, 'w').write(str(g.pid)); time.sleep(60)"
    )
    rc, wall, _ = run_child([sys.executable, "-c", script], tmp_path, timeout_s=3.0)
    assert rc is None and 3.0 <= wall < 20.0
    grandchild = int(pid_file.read_text())
    deadline = time.monotonic() + 5.0
    while _running(grandchild) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _running(grandchild)
    rc, wall, _ = run_child([sys.executable, "-c", "raise SystemExit(3)"], tmp_path, timeout_s=30.0)
    assert rc == 3 and wall < 30.0


def test_pair_counts_of_ours_and_of_the_peer_are_the_same_definition():
    """Our count (neighbour table, skin included, filtered to the support) and the PySPH side's (a
    k-d tree over all points) give the brute-force count of (moving i, any j != i, |r_ij| < 2h)."""
    from types import SimpleNamespace

    from hybridgran.bench.peer_case import pairs_within
    from hybridgran.bench.throughput import pairs_in_support

    rng = np.random.default_rng(3)
    h, n_moving = 0.01, 60
    pos = np.vstack([rng.random((n_moving, 2)) * 0.1, np.column_stack([np.linspace(0, 0.1, 20), np.full(20, -0.005)])])
    pos[n_moving] = pos[0] + [2 * h, 0.0]  # a pair at exactly the support: not counted
    d = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
    r_list = 2.4 * h  # the table holds a skin beyond the support
    table = [
        [j for j in range(len(pos)) if j != i and d[i, j] < r_list and (i < n_moving or j < n_moving)]
        for i in range(len(pos))
    ]
    nbr = np.zeros((len(pos), max(map(len, table))), np.int64)
    for i, row in enumerate(table):
        nbr[i, : len(row)] = row
    nl = SimpleNamespace(nbr=nbr, nnb=np.array([len(r) for r in table]))
    brute = int(np.count_nonzero((d[:n_moving] < 2 * h) & ~np.eye(len(pos), dtype=bool)[:n_moving]))
    assert brute > n_moving and sum(len(r) for r in table[:n_moving]) > brute  # the skin is really there
    assert pairs_in_support(SimpleNamespace(nf=n_moving, pos=pos), nl, h) == brute
    assert pairs_within(pos, n_moving, 2 * h) == brute


def test_shared_machine_times_alternate_runs_beside_a_process_that_runs_then(tmp_path, monkeypatch):
    """Each 'beside' run starts while the busy child is runnable (what hybridgran.jit reads at import,
    /proc/stat procs_running), which is gone after it; the ratio is of the medians of each kind, the
    untimed warm-up left out."""
    from hybridgran.bench import shared_machine as sm
    from hybridgran.jit import others_running

    seen, busy_pids = [], []

    def fake_case(label, scene, settings, out_dir, timeout_s, threads):
        busy = [int(p.name) for p in Path("/proc").glob("[0-9]*") if _cmdline(p) == list(sm.BUSY)]
        seen.append((label, others_running(), busy))
        busy_pids.extend(busy)
        wall = {"warmup": 99.0, "alone0": 10.0, "beside0": 25.0, "alone1": 12.0, "beside1": 19.0}[label]
        summary = {"wall_time_s": wall, "n_particles": 9, "n_steps": 5}
        return RunResult(label, out_dir, "ok", wall + 1.0, summary=summary)

    monkeypatch.setattr(sm, "run_collapse_case", fake_case)
    out = sm.shared_machine("one-sided", {}, tmp_path, repeats=2, say=lambda text: None)
    assert [label for label, _, _ in seen] == ["warmup", "alone0", "beside0", "alone1", "beside1"]
    for label, running, busy in seen:
        if label.startswith("beside"):
            assert running >= 1 and len(busy) == 1, (label, running, busy)
        else:
            assert busy == []
    assert not any(Path(f"/proc/{pid}").exists() and _cmdline(Path(f"/proc/{pid}")) for pid in busy_pids)
    assert (out["wall_alone_s"], out["wall_beside_s"]) == (11.0, 22.0)
    assert out["ratio"] == 2.0 and out["target_met"] and out["repeats"] == 2
    out = sm.summarise([{**r, "wall_time_s": r["wall_time_s"] * (1.5 if r["beside"] else 1)} for r in out["runs"]])
    assert out["ratio"] == 3.0 and not out["target_met"]


def _cmdline(proc_dir):
    try:
        return (proc_dir / "cmdline").read_bytes().decode(errors="replace").split("\0")[:-1]
    except OSError:
        return None


def test_readme_row_of_the_pair_loops_per_entry():
    from hybridgran.bench.tables import readme_table

    loops = {"kernels.equations3d.velocity_gradient_3d": 3.0, "kernels.equations3d.accelerations_3d": 5.0}
    bd = {
        "threads": 2,
        "pair_loop_ns_per_entry": loops,
        "bound_ns_per_entry": 1.0,
        "pair_loops_cap_sph_vs_bound": 0.125,
    }
    bd.update(pair_loops_vs_bound_per_entry=8.0, pair_loops_vs_bound_per_entry_target=3.5)
    size = {"rows": [{"n_particles": 9360, "order": "random"}], "step_breakdown": bd}
    machine = {"cpu_count": 2, "cpu_model": "x", "load_average": None}
    data = {
        "suite": "quick",
        "metadata": {"machine": machine, "date": "d"},
        "rows": [],
        "throughput": {"sizes": [size]},
    }
    assert "| 8.00 x (3.00 + 5.00 against 1.00; 0.12) | <= 3.5 x |" in readme_table(data)


def test_suites_are_what_the_issue_asks():
    for name in ("quick", "full"):
        s = SUITES[name]
        assert len(s.spacings) >= 4 and len(s.dt_factors) >= 2
        assert s.default_dt_factor in s.dt_factors
    full = SUITES["full"]
    assert set(full.memory_counts) == {100_000, 1_000_000}
    assert min(full.stability.aspect_ratios) <= 0.5 and max(full.stability.aspect_ratios) >= 4
    assert min(full.stability.packings) <= 0.52 and max(full.stability.packings) >= 0.62
    assert full.stability.long_factor >= 10 and full.stability.disorder > 0
    assert full.dem_grid and full.shear_grid and full.peer


# ---- the quick suite, once (the slow tier: ~4-8 min on 2 cores) -------------------------------------
@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    from hybridgran.cli import main

    out = tmp_path_factory.mktemp("bench_quick")
    rc = main(["bench", "--suite", "quick", "--out", str(out), "--no-peer"])
    return rc, out


def _no_nan(text):
    def reject(name):
        raise AssertionError(f"bench.json holds {name}")

    return json.loads(text, parse_constant=reject)


@pytest.mark.slow
@pytest.mark.bench
def test_quick_suite_runs_and_writes_bench_json(quick):
    rc, out = quick
    data = _no_nan((out / "bench.json").read_text())
    failed = {k: v["reason"] for k, v in data["sections"].items() if v["status"] == "failed"}
    assert rc == 0 and not failed, failed
    assert data["format"] == "hybridgran-bench" and data["suite"] == "quick"
    assert set(data["sections"]) == set(SECTIONS)
    machine = data["metadata"]["machine"]
    assert machine["cpu_count"] >= 1 and "cpu_model" in machine
    assert data["metadata"]["versions"]["numba"] and data["metadata"]["date"]


@pytest.mark.slow
@pytest.mark.bench
def test_quick_rows_schema(quick):
    _, out = quick
    data = json.loads((out / "bench.json").read_text())
    rows = data["rows"]
    sph = [r for r in rows if r["solver"] == "sph"]
    assert len({r["resolution"] for r in sph}) >= 4 and len({r["dt_factor"] for r in sph}) >= 2
    assert sum(r["is_default"] for r in sph) == 1 and sum(r["is_reference"] for r in sph) == 1
    for row in rows:
        assert set(ROW_FIELDS) <= set(row), set(ROW_FIELDS) - set(row)
        assert row["wall_time_s"] > 0
        if row["status"] == "ok" and row["solver"] != "shearcell":
            assert row["n_particles"] > 0 and row["n_steps"] > 0
        for key in ERROR_KEYS + tuple(k + "_dem" for k in ERROR_KEYS):
            value = row[key]
            if value is None:
                assert row.get("error_reasons", {}).get(key), f"{row['label']}: {key} null without a reason"
            else:
                assert math.isfinite(value) and value >= 0


@pytest.mark.slow
@pytest.mark.bench
def test_quick_reference_repeats(quick):
    _, out = quick
    data = json.loads((out / "bench.json").read_text())
    sc = data["sph_convergence"]
    repeats = [r for r in data["rows"] if r["study"] == REPEAT_STUDY]
    ref = next(r for r in data["rows"] if r["solver"] == "sph" and r["is_reference"])
    assert sc["reference_repeats"] == len(repeats) >= 1
    assert {r["seed"] for r in repeats} == set(range(1, len(repeats) + 1))
    for r in repeats:
        assert r["status"] == "ok" and r["resolution"] == ref["resolution"] and r["dt_factor"] == ref["dt_factor"]
    # the spread is the largest error of the repeats against the reference, measure by measure
    for key in ERROR_KEYS:
        assert sc["reference_spread"][key] == max(r[key] for r in repeats)
    assert "repeated" in (out / "README_table.md").read_text()


@pytest.mark.slow
@pytest.mark.bench
def test_quick_sections_content(quick):
    _, out = quick
    data = json.loads((out / "bench.json").read_text())
    tp = data["throughput"]["sizes"][0]["rows"]
    threads = {r["threads"] for r in tp if r["order"] == "cell-sorted"}
    assert 1 in threads
    for r in tp:
        assert r["pair_interactions_per_s"] > 0 and r["bound_pair_interactions_per_s"] > 0 and r["sph_vs_bound"] > 0
    bd = data["throughput"]["sizes"][0]["step_breakdown"]
    # the two pair loops are part of the step (exclusive times of the same steps) and both were seen
    assert 0 < bd["pair_loops_s"] < bd["step_time_s"] and bd["bound_sum_s"] > 0
    assert (
        len([k for k in bd["per_step_s"] if k.split(".")[-1].startswith(("velocity_gradient_", "accelerations_"))]) == 2
    )
    assert bd["pair_loops_cap_sph_vs_bound"] == pytest.approx(bd["bound_sum_s"] / bd["pair_loops_s"])
    # per table entry: the same two times over the same entries, so the ratio is the cap's inverse
    assert bd["pair_loops_vs_bound_per_entry"] == pytest.approx(1 / bd["pair_loops_cap_sph_vs_bound"])
    loops_ns = sum(bd["pair_loop_ns_per_entry"].values())
    assert loops_ns * bd["table_entries"] == pytest.approx(1e9 * bd["pair_loops_s"])
    assert bd["table_entries"] > data["throughput"]["sizes"][0]["rows"][0]["pairs_per_step"]  # the skin
    peer = data["throughput"]["peer"]
    assert peer["status"] in ("ok", "skipped", "unavailable") and (peer["status"] == "ok" or peer["reason"])
    for r in data["memory"]["sph"] + data["memory"]["sph_3d"]:
        assert abs(r["n_particles"] - r["target_n_particles"]) < 0.1 * r["target_n_particles"], r
        # at least the positions, velocities and stresses the solver holds; the peak measured at least
        # the size of the arrays that exist at the end (tracemalloc misses arrays Numba allocates)
        peak = max(r["rss_bytes_per_particle"], r["tracemalloc_bytes_per_particle"])
        assert 100 < r["solver_array_bytes_per_particle"] <= 1.05 * peak, r
    oh = data["dem_overhead"]
    if data["sections"]["dem_overhead"]["status"] == "ok":
        assert oh["bare_n_steps"] == oh["n_steps"] > 0  # the bare run ran the very same deck
        assert oh["in_run_overhead_s"] > 0 and oh["ours_cpu_time_s"] > 0 and oh["bare_lmp_cpu_time_s"] > 0
        assert oh["overhead_s"] == pytest.approx(oh["ours_wall_time_s"] - oh["bare_lmp_wall_time_s"])
    sm = data["shared_machine"]
    assert sm["repeats"] == SUITES["quick"].shared_machine_repeats >= 2 and len(sm["runs"]) == 2 * sm["repeats"]
    assert [r["beside"] for r in sm["runs"]] == [False, True] * sm["repeats"]  # alternating
    assert len({r["n_steps"] for r in sm["runs"]}) == 1  # the same run each time
    assert sm["ratio"] == pytest.approx(sm["wall_beside_s"] / sm["wall_alone_s"])
    assert sm["target_met"] == (sm["ratio"] <= sm["ratio_target"])
    st = data["stability"]
    assert st["n_cases"] == sum(st["counts"].values()) and st["n_cases"] >= 8
    pp = data["memory"]["postprocess"]
    assert all(r["tracemalloc_peak_bytes"] for r in pp["rows"]), pp["rows"]
    skips = data["skips"]["rows"]
    assert {"kinetic_stress_off", "output_thinning", "dimension_2d"} <= {r["skip"] for r in skips}
    for r in (r for r in skips if r.get("timed_repeats")):
        assert r["timed_repeats"] == SUITES["quick"].skip_repeats == len(r["wall_times_with_skip_s"]), r
        assert r["wall_time_with_skip_s"] == min(r["wall_times_with_skip_s"]), r
        assert r["repeats_identical"] is True, r  # same settings, same deposit
    base = data["skips"]["baseline_spread"]
    assert base["repeats"] == SUITES["quick"].skip_spread_repeats == len(base["errors"])
    assert all(base["spread"][k] == max(e[k] for e in base["errors"]) >= 0 for k in ERROR_KEYS), base
    assert data["skips"]["spread"] == base["spread"] and "baseline" in data["skips"]["spread_source"]
    for r in skips:
        assert r["measured"] or r["reason"]


@pytest.mark.slow
@pytest.mark.bench
def test_quick_tables_and_figures(quick):
    _, out = quick
    header = (out / "runs.csv").read_text().splitlines()[0].split(",")
    assert header[: len(ROW_FIELDS)] == list(ROW_FIELDS)
    stability = read_csv(out / "stability.csv")
    assert set(stability["status"]) <= set(CLASSES)
    for name in ("throughput.csv", "skips.csv", "convergence_order.csv", "memory_postprocess.csv"):
        assert (out / name).stat().st_size > 0
    for name in ("pareto_sph.png", "convergence_sph.png", "throughput.png", "stability_map.png"):
        head = (out / name).read_bytes()[:24]
        assert head[:8] == b"\x89PNG\r\n\x1a\n", name
        width, height = struct.unpack(">II", head[16:24])
        assert width > 100 and height > 100
    table = (out / "README_table.md").read_text()
    assert "| quantity | value | target |" in table and "hybridgran bench --suite" in table
    assert "nan" not in table.lower().replace("n/a", "")


def test_a_skip_change_within_the_reference_spread_is_marked_so():
    from hybridgran.bench.skips import mark_within_spread

    spread = {"err_runout_rel": 0.06, "err_height_rel": 1e-5, "err_angle_deg": 4.0, "err_profile_l2": 0.07}
    base = {
        "solver": "sph",
        "changes_answer": True,
        "err_runout_rel": 0.0,
        "err_height_rel": 1e-4,
        "err_profile_l2": 0.02,
    }
    inside = {**base, "skip": "a", "err_angle_deg": 1.4, "exceeds_tolerance": ["err_angle_deg"]}
    outside = {**base, "skip": "b", "err_angle_deg": 4.7, "exceeds_tolerance": ["err_angle_deg"]}
    same = {**base, "skip": "c", "changes_answer": False, "err_angle_deg": 0.1, "exceeds_tolerance": []}
    mark_within_spread([inside, outside, same], spread)
    # the height change (1e-4) is above the spread but within the tolerance: it does not count
    assert inside["within_reference_spread"] is True and outside["within_reference_spread"] is False
    assert "within_reference_spread" not in same
    rows = [dict(inside)]
    rows[0].pop("within_reference_spread")
    mark_within_spread(rows, {**spread, "err_angle_deg": None})  # no spread measured: nothing marked
    assert "within_reference_spread" not in rows[0]


def test_resume_reuses_only_a_finished_case_with_the_same_command(tmp_path, monkeypatch):
    import hybridgran.bench.runs as br

    calls = []

    def fake_child(argv, out_dir, timeout_s, threads=None):
        calls.append(list(argv))
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / "summary.json").write_text(json.dumps({"runout_m": 0.1 + 0.01 * len(calls)}))
        write_csv(out_dir / "profiles.csv", {"time_s": [1.0, 1.0], "x_m": [0.0, 0.1], "height_m": [0.05, 0.0]})
        return (1 if "sph.seed=9" in argv else 0), 2.5, ""

    monkeypatch.setattr(br, "run_child", fake_child)
    case = tmp_path / "case"
    first = br.run_collapse_case("c", "one-sided", {"sph.spacing_m": 2e-3}, case, resume=True)
    again = br.run_collapse_case("c", "one-sided", {"sph.spacing_m": 2e-3}, case, resume=True)
    assert len(calls) == 1 and again.resumed and not first.resumed
    assert again.wall_time_s == 2.5 and again.summary == first.summary and again.ok
    br.run_collapse_case("c", "one-sided", {"sph.spacing_m": 2e-3}, case)  # no --resume: runs
    br.run_collapse_case("c", "one-sided", {"sph.spacing_m": 1e-3}, case, resume=True)  # other settings: runs
    assert len(calls) == 3
    br.run_collapse_case("c", "one-sided", {"sph.seed": 9}, case)  # failed exit
    br.run_collapse_case("c", "one-sided", {"sph.seed": 9}, case, resume=True)  # is run again
    assert len(calls) == 5


def test_resume_reuses_a_finished_shear_cell_case(tmp_path, monkeypatch):
    import shutil

    import hybridgran.bench.convergence as convergence
    import hybridgran.dem.calibration as calibration
    from hybridgran import engines
    from hybridgran.constitutive.lawfile import default_law_path

    calls = []

    def fake_calibrate(preset, packings, out, **kw):
        calls.append(kw["overrides"])
        out.mkdir(parents=True, exist_ok=True)
        shutil.copy(default_law_path(), out / "law.json")
        summary = {
            "wall_time_s": 2.0,
            "lammps_time_s": 1.5,
            "cases": {"shear_500Pa_settled": {"late_loading_tau_over_P": 0.3}},
        }
        (out / "summary.json").write_text(json.dumps(summary))
        return summary

    monkeypatch.setattr(calibration, "calibrate", fake_calibrate)
    monkeypatch.setattr(engines.get("lammps"), "available", lambda: True)
    grid = ({"velocity_mps": 0.01}, {"velocity_mps": 0.01, "natoms": 3000})
    suite = SUITES["smoke"].__class__("t", "test", shear_grid=grid)
    for resume, expected_calls in ((False, 2), (True, 2), (False, 4)):
        ctx = Context(suite, tmp_path, progress=False, resume=resume)
        convergence.shear_convergence(ctx)
        assert len(calls) == expected_calls
        assert [r["resumed"] for r in ctx.rows] == [resume, resume]
        assert all(r["err_tau_over_p_rel"] == 0.0 for r in ctx.rows)
