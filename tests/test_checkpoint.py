"""Checkpoints of the SPH collapse: a run killed (SIGKILL) at random moments and resumed writes the
same bytes as one never stopped; a checkpoint is data only (a crafted one cannot run code) and a
damaged, edited or foreign one is refused with one line."""

import filecmp
import os
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from hybridgran.config.scene import load_scene
from hybridgran.errors import InputError
from hybridgran.io import checkpoint
from hybridgran.io.files import read_json
from hybridgran.sph.run import CHECKPOINT, run_collapse

ROOT = Path(__file__).resolve().parents[1]
SMALL = {  # 300 particles, about 0.7 s of stepping; the density filter and sleeping on, to be restored too
    "physics.dimension": 2,
    "sph.spacing_m": 0.004,
    "sph.t_end_s": 0.15,
    "physics.side_wall_friction": False,
    "sph.density_filter_every": 5,
    "sph.checkpoint_every": 2,
    "output.figures": False,
}
SAME_BYTES = ("profiles.csv", "energy.csv", "collapse.pvd")


def cli(out, *extra):
    sets = [a for key, value in SMALL.items() for a in ("--set", f"{key}={str(value).lower()}")]
    cmd = [sys.executable, "-m", "hybridgran", "collapse", "--scene", "one-sided", *sets, "--out", str(out), "--quiet"]
    env = {**os.environ, "PYTHONPATH": str(ROOT), "NUMBA_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"}
    return subprocess.Popen([*cmd, *extra], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def finish(proc):
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    return out, err


def stamp(path):
    try:
        st = path.stat()
    except FileNotFoundError:
        return None
    return st.st_ino, st.st_mtime_ns


def until_new_checkpoint(proc, out):
    """Wait until ``proc`` has replaced out/checkpoint.npz (or ended); seconds waited."""
    before, start = stamp(out / CHECKPOINT), time.perf_counter()
    while proc.poll() is None and stamp(out / CHECKPOINT) in (before, None):
        time.sleep(0.005)
    return time.perf_counter() - start


def test_a_run_killed_at_random_moments_resumes_bit_identically(tmp_path):
    """Kill 1 lands before the first checkpoint (the start, the settling), kills 2-4 at a random
    moment of the collapse after the resumed run's first checkpoint; then a resume runs to the end
    (the stepping gets faster as particles fall asleep: a late kill may find the run finished)."""
    whole, killed = tmp_path / "whole", tmp_path / "killed"
    finish(cli(tmp_path / "warm"))  # compiles the kernels, so that the timed runs below all start warm
    proc = cli(whole)
    first = until_new_checkpoint(proc, whole)  # the first checkpoint is written just after the settling
    finish(proc)
    stepping = read_json(whole / "summary.json")["stepping_wall_time_s"]
    rng = np.random.default_rng(18)
    kills, ended = 0, False
    for k, fraction in enumerate(rng.uniform(0.1, 0.9, 4)):
        proc = cli(killed, *(["--resume"] if k else []))
        if k == 0:
            time.sleep(fraction * first)
        else:
            until_new_checkpoint(proc, killed)
            time.sleep(0.3 * fraction * stepping)
        if proc.poll() is not None:  # finished before the kill
            finish(proc)
            ended = True
            break
        proc.send_signal(signal.SIGKILL)
        proc.communicate()
        kills += 1
        status = read_json(killed / "summary.json")["status"] if (killed / "summary.json").is_file() else None
        assert status in (None, "partial", "ok")  # written at each checkpoint, marked partial until the end
        if status == "ok":  # killed after its last write
            break
    else:
        finish(cli(killed, "--resume"))
        ended = True
    assert kills >= 2
    for name in SAME_BYTES:
        assert filecmp.cmp(whole / name, killed / name, shallow=False), name
    frames = sorted(p.name for p in (whole / "frames").iterdir())
    assert len(frames) > 5 and frames == sorted(p.name for p in (killed / "frames").iterdir())
    for name in frames:
        assert filecmp.cmp(whole / "frames" / name, killed / "frames" / name, shallow=False), name
    assert read_json(killed / "summary.json")["status"] == "ok"
    for folder in (killed, killed / "frames"):
        assert not [p.name for p in folder.iterdir() if p.name.startswith(".")]  # no temporaries left
    assert not (killed / CHECKPOINT).exists() or not ended  # a finished run removes its checkpoint


@pytest.fixture(scope="module")
def kept(tmp_path_factory):
    """A short run that keeps its last checkpoint, and that checkpoint's bytes."""
    out = tmp_path_factory.mktemp("kept")
    scene = load_scene("one-sided", {**SMALL, "sph.t_end_s": 0.02})
    run_collapse(scene, out_dir=out, keep_checkpoint=True, progress=False)
    return scene, out, (out / CHECKPOINT).read_bytes()


def resume(scene, out, data):
    (out / CHECKPOINT).write_bytes(data)
    return run_collapse(scene, out_dir=out, resume=True, progress=False)


def test_a_kept_checkpoint_resumes_to_the_same_deposit(kept):
    scene, out, data = kept
    first = read_json(out / "summary.json")
    again = resume(scene, out, data)
    assert again["runout_m"] == first["runout_m"] and again["n_steps"] == first["n_steps"]


def test_a_crafted_checkpoint_cannot_run_code(kept, tmp_path):
    scene, out, _ = kept
    marker = tmp_path / "ran"

    class Payload:  # unpickling it would create the marker file
        def __reduce__(self):
            return (open, (str(marker), "w"))

    path = out / CHECKPOINT
    with open(path, "wb") as fh:
        np.savez(fh, meta=np.array([Payload()], dtype=object))
    with pytest.raises(InputError, match="not a readable checkpoint"):
        run_collapse(scene, out_dir=out, resume=True, progress=False)
    assert not marker.exists()


def test_a_damaged_edited_or_foreign_checkpoint_is_refused(kept, tmp_path):
    scene, out, data = kept
    with pytest.raises(InputError, match="not a readable checkpoint"):
        resume(scene, out, data[: len(data) // 2])  # truncated by a full disc
    (out / CHECKPOINT).write_bytes(data)
    _, arrays = checkpoint.read(out / CHECKPOINT)
    arrays["p_pos"][0, 0] += 1e-3  # one particle moved, the checksum left as it was
    edited = tmp_path / "edited.npz"
    with open(edited, "wb") as fh:
        head = zipfile.ZipFile(out / CHECKPOINT).read("meta.npy")
        np.savez(fh, **arrays)
    with zipfile.ZipFile(edited, "a") as z:
        z.writestr("meta.npy", head)
    with pytest.raises(InputError, match="does not match its checksum"):
        resume(scene, out, edited.read_bytes())
    other = load_scene("one-sided", {**SMALL, "sph.t_end_s": 0.02, "physics.initial_packing": 0.58})
    with pytest.raises(InputError, match="different scene"):
        resume(other, out, data)


def test_a_3d_run_continued_from_a_mid_run_checkpoint_is_bit_identical(tmp_path, monkeypatch):
    """The channel's depth resolved (mirror planes, the 3-D kernels), every thread Numba has: a run
    stopped at 0.04 s with its checkpoint kept and resumed to 0.08 s ends as the run never stopped."""
    monkeypatch.setenv("HYBRIDGRAN_THREADS", "2")
    bed = {
        **SMALL,
        "physics.dimension": 3,
        "sph.spacing_m": 0.0015,
        "sph.depth_layers": 3,
        "column.width_m": 0.024,
        "column.height_m": 0.018,
    }
    whole, resumed, final_whole, final_resumed = tmp_path / "whole", tmp_path / "resumed", {}, {}
    run_collapse(load_scene("one-sided", {**bed, "sph.t_end_s": 0.08}), out_dir=whole, final_state=final_whole)
    run_collapse(load_scene("one-sided", {**bed, "sph.t_end_s": 0.04}), out_dir=resumed, keep_checkpoint=True)
    scene = load_scene("one-sided", {**bed, "sph.t_end_s": 0.08})
    run_collapse(scene, out_dir=resumed, resume=True, final_state=final_resumed)
    for name in SAME_BYTES:
        assert filecmp.cmp(whole / name, resumed / name, shallow=False), name
    for key in ("positions", "velocities", "packing_fraction"):
        np.testing.assert_array_equal(final_whole[key], final_resumed[key])
