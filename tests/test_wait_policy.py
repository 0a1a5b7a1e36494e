"""The OpenMP wait policy follows the machine's load (hybridgran.jit.wait_policy): spinning threads
alone, sleeping ones beside other runnable processes."""

from hybridgran.jit import CHOSEN_POLICY, choose_wait_policy, others_running, wait_policy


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


def test_the_users_policy_is_kept_and_a_parents_choice_is_made_again():
    env = {}
    assert choose_wait_policy(env, 1) == "PASSIVE" and env == {"OMP_WAIT_POLICY": "PASSIVE", CHOSEN_POLICY: "PASSIVE"}
    child = dict(env)  # what a child process inherits; alone, its threads spin again
    assert choose_wait_policy(child, 0) is None and child == {}
    user = {"OMP_WAIT_POLICY": "ACTIVE"}
    assert choose_wait_policy(user, 1) == "ACTIVE" and user == {"OMP_WAIT_POLICY": "ACTIVE"}
    user = {"OMP_WAIT_POLICY": "PASSIVE", CHOSEN_POLICY: "ACTIVE"}  # set by the user after a parent chose
    assert choose_wait_policy(user, 0) == "PASSIVE" and user["OMP_WAIT_POLICY"] == "PASSIVE"
