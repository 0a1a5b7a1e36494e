"""The OpenMP wait policy follows the machine's load (hybridgran.jit.wait_policy): spinning threads
alone, sleeping ones beside other runnable processes."""

from hybridgran.jit import others_running, wait_policy


def test_others_running_reads_procs_running_less_this_process(tmp_path):
    stat = tmp_path / "stat"
    stat.write_text("cpu  1 2 3 4\nprocs_running 3\nprocs_blocked 0\n")
    assert others_running(stat) == 2
    stat.write_text("procs_running 1\n")
    assert others_running(stat) == 0
    assert others_running(tmp_path / "missing") == 0


def test_passive_only_where_others_run():
    assert wait_policy(0) is None
    assert wait_policy(1) == "PASSIVE"
