"""The thread policy's decisions, on a fake clock: step times are given per thread count."""

import itertools
import threading
from collections.abc import Callable

import pytest

from sim import parallel
from sim.parallel import ThreadPolicy


class Machine:
    """A fake machine: a step at ``count`` threads takes ``cost(count, step)`` seconds."""

    def __init__(self, cost: Callable[[int, int], float]) -> None:
        self.cost = cost
        self.now = 0.0
        self.count = 0  # 0: never applied
        self.applied: list[int] = []
        self.step = 0

    def apply(self, n: int) -> None:
        self.count = n
        self.applied.append(n)

    def clock(self) -> float:
        return self.now

    def run(
        self, policy: ThreadPolicy, steps: int, wait: Callable[[int], float] = lambda step: 0.0
    ) -> list[int]:
        """Step ``steps`` times, waiting ``wait(step)`` seconds before each; the count of each
        step."""
        counts = []
        for _ in range(steps):
            self.now += wait(self.step)
            policy.begin()
            counts.append(self.count)
            self.now += self.cost(self.count, self.step)
            self.step += 1
            policy.end()
        return counts


def _policy(machine: Machine, agents: int = 1024, **kwargs) -> ThreadPolicy:
    kwargs.setdefault("cores_taken", lambda extra: False)  # only the timings decide
    return ThreadPolicy(agents, clock=machine.clock, apply=machine.apply, most=2, **kwargs)


@pytest.fixture(autouse=True)
def _policy_thread():
    """Each test on a thread the policy may drive (as a fresh thread is)."""
    with parallel.thread_setting():
        parallel.auto_threads()
        yield


def quiet(n: int, step: int) -> float:
    return {1: 1.0e-3, 2: 0.7e-3}[n]


def one_core_busy(n: int, step: int) -> float:
    return {1: 1.0e-3, 2: 2.5e-3}[n]


def test_a_quiet_machine_gets_both_threads_after_the_first_window():
    machine = Machine(quiet)
    policy = _policy(machine)
    counts = machine.run(policy, 2000)
    assert counts[0] == 1
    assert counts.index(2) <= parallel.SETTLE + 1 + parallel.WINDOW + 1
    assert policy.choice == 2
    assert counts[-1] == 2
    assert machine.now < 1.02 * 2000 * quiet(2, 0)  # the start and comparisons on one thread
    assert all(choice == 2 for _, choice, _ in policy.decisions)


def test_beside_a_busy_core_the_load_look_missed_a_short_run_loses_little():
    machine = Machine(one_core_busy)  # cores_taken says free: only the timings tell
    policy = _policy(machine)
    machine.run(policy, 100)
    assert machine.now < 1.10 * 100 * one_core_busy(1, 0)


def test_with_the_cores_taken_at_the_start_one_thread_first_then_the_faster():
    machine = Machine(quiet)
    looks = iter([True])  # busy at the start only
    policy = _policy(machine, cores_taken=lambda extra: next(looks, False))
    counts = machine.run(policy, 2000)
    assert counts[0] == 1
    assert counts.index(2) <= parallel.SETTLE + 1 + parallel.WINDOW + 1
    assert policy.choice == 2


def test_beside_a_busy_core_it_stays_on_one_thread_and_compares_rarely():
    machine = Machine(one_core_busy)
    policy = _policy(machine)
    counts = machine.run(policy, 20_000)
    assert policy.choice == 1 and counts[-1] == 1
    assert all(choice == 1 for _, choice, _ in policy.decisions)
    two = policy.steps_at[2]
    # each comparison stops once its time passes what the window takes on one thread
    assert two <= len(policy.decisions) * (parallel.SETTLE + parallel.WINDOW // 2 + 1)
    wall = machine.now
    assert wall < 1.03 * 20_000 * 1.0e-3  # within the budget of one thread's pace


def test_comparisons_back_off_while_the_choice_stands():
    machine = Machine(one_core_busy)
    policy = _policy(machine, budget=1.0)  # the budget never delays one here
    machine.run(policy, 40_000)
    assert [choice for _, choice, _ in policy.decisions[:2]] == [1, 1]  # then it stands
    steps = [step for step, _, _ in policy.decisions[1:]]
    gaps = [b - a for a, b in itertools.pairwise(steps)]
    assert gaps[0] >= parallel.FIRST_INTERVAL
    assert all(b >= a for a, b in itertools.pairwise(gaps))  # growing
    assert max(gaps) <= parallel.MAX_INTERVAL + 2 * (parallel.WINDOW + parallel.SETTLE)
    assert max(gaps) >= parallel.MAX_INTERVAL


@pytest.mark.parametrize("slower", [0.98, 1.03])
def test_on_cores_that_look_free_more_threads_win_ties(slower):
    machine = Machine(lambda n, step: 1.0e-3 if n == 1 else slower * 1.0e-3)  # < GAIN apart
    policy = _policy(machine)
    machine.run(policy, 3000)
    assert policy.choice == 2
    assert policy.steps_at[2] > 0.97 * 3000


def test_on_cores_that_look_taken_nearly_equal_times_keep_one_thread():
    machine = Machine(lambda n, step: 1.0e-3 if n == 1 else 0.98e-3)  # < GAIN faster
    policy = _policy(machine, cores_taken=lambda extra: True, max_interval=512)
    machine.run(policy, 6000)  # comparisons at the longest interval: ties keep the choice
    assert policy.steps_at[2] > 0  # it did compare
    assert {choice for _, choice, _ in policy.decisions} == {1}


def test_nearly_equal_times_keep_two_threads_once_chosen():
    change = 1000  # two threads clearly faster until then, barely after
    machine = Machine(lambda n, step: quiet(n, step) if step < change or n == 2 else 0.71e-3)
    policy = _policy(machine)
    machine.run(policy, 4000)
    assert policy.choice == 2
    assert {choice for step, choice, _ in policy.decisions if step > change} == {2}


def test_a_busy_core_arriving_is_noticed_within_a_few_windows():
    arrival = 3000
    machine = Machine(lambda n, step: quiet(n, step) if step < arrival else one_core_busy(n, step))
    policy = _policy(machine)
    counts = machine.run(policy, 6000)
    assert counts[arrival - 1] == 2
    back_to_one = counts.index(1, arrival)
    assert back_to_one - arrival <= 2 * parallel.WINDOW  # the step times rose: compare at once
    after = counts[back_to_one : back_to_one + 1000]
    assert after.count(2) <= 2 * (parallel.SETTLE + parallel.WINDOW)  # a comparison or two
    assert policy.choice == 1


def test_the_core_freed_again_is_used_by_the_next_comparisons():
    leaves = 2000
    machine = Machine(lambda n, step: one_core_busy(n, step) if step < leaves else quiet(n, step))
    policy = _policy(machine)
    counts = machine.run(policy, leaves + 2 * parallel.MAX_INTERVAL)
    assert counts[leaves - 1] == 1
    assert policy.choice == 2
    assert counts.index(2, leaves) - leaves <= parallel.MAX_INTERVAL + 2 * parallel.WINDOW


def test_a_metrics_sample_in_a_window_delays_the_choice_at_most_a_little():
    """A sample (one step in 100 ten times slower) is left out of a window's time, or ends a
    comparison of more threads that it falls in; the next one decides."""

    def cost(n: int, step: int) -> float:
        return quiet(n, step) * (10.0 if step % 100 == 50 else 1.0)

    for offset in range(0, 100, 3):  # the sample at every place of the windows
        machine = Machine(cost)
        machine.step = offset
        policy = _policy(machine)
        counts = machine.run(policy, 1500)
        assert policy.choice == 2, offset
        assert counts.count(2) > 0.75 * len(counts), offset


def test_a_far_slower_count_costs_at_most_the_budget():
    machine = Machine(lambda n, step: 1.0e-3 if n == 1 else 50.0e-3)  # a crowded machine
    policy = _policy(machine)
    machine.run(policy, 50_000)
    one_thread = 50_000 * 1.0e-3
    first = 50.0e-3  # one step of a comparison: it ends there (no budget before it)
    assert machine.now <= one_thread * (1 + parallel.BUDGET) + first
    assert policy.choice == 1


def test_a_lucky_window_is_taken_back_soon():
    """Two threads look faster in one window (the other process paused), then are not."""
    lucky = range(12, 24)

    def cost(n: int, step: int) -> float:
        return quiet(n, step) if step in lucky else one_core_busy(n, step)

    machine = Machine(cost)
    looks = iter([True])  # on one thread first: the other process is there
    policy = _policy(machine, cores_taken=lambda extra: next(looks, False))
    counts = machine.run(policy, 2000)
    assert policy.decisions[0][1] == 2  # fooled
    assert counts.index(1, lucky.stop) - lucky.stop <= 2 * parallel.WINDOW
    assert policy.steps_at[2] < 0.03 * 2000


def test_paced_steps_keep_one_thread():
    """A live session at its real-time pace: a 1 ms step every 10 ms."""
    machine = Machine(quiet)
    policy = _policy(machine)
    counts = machine.run(policy, 5000, wait=lambda step: 10.0e-3 - quiet(1, step))
    first = parallel.SETTLE + 1 + parallel.WINDOW  # started on both: the cores were free
    assert counts[first:].count(2) == 0
    assert policy.choice == 1


def test_a_sample_between_two_steps_is_not_pacing():
    machine = Machine(quiet)
    policy = _policy(machine)
    counts = machine.run(policy, 3000, wait=lambda step: 8.0e-3 if step % 100 == 0 else 0.0)
    assert counts.count(2) > 0.97 * len(counts)


def test_steps_that_become_paced_give_the_threads_back():
    flat_out = 2000  # then the session plays at its real-time pace
    machine = Machine(quiet)
    policy = _policy(machine)
    counts = machine.run(policy, 4000, wait=lambda step: 0.0 if step < flat_out else 9.0e-3)
    assert counts[flat_out - 1] == 2
    assert counts.index(1, flat_out) - flat_out <= 2 * parallel.WINDOW
    assert counts[flat_out + 2 * parallel.WINDOW :].count(2) == 0
    # and back to flat out: the threads again at a later comparison
    more = machine.run(policy, 2 * parallel.MAX_INTERVAL)
    assert more[-1] == 2


def test_with_the_cores_taken_more_threads_are_tried_only_at_the_longest_interval():
    """Other processes run on every core: no comparison, bar one per MAX_INTERVAL."""
    machine = Machine(one_core_busy)
    asked = []
    policy = _policy(machine, cores_taken=lambda extra: asked.append(extra) or True)
    steps = 5 * parallel.MAX_INTERVAL
    machine.run(policy, steps)
    assert set(asked) == {1}
    assert policy.choice == 1
    tried = [d for d in policy.decisions if len(d[2]) == 2]  # the ones that timed both
    assert 1 <= len(tried) <= steps // parallel.MAX_INTERVAL
    assert policy.steps_at[2] <= 2 * len(tried) * (parallel.SETTLE + parallel.WINDOW)


def test_a_core_taken_for_one_step_does_not_skip_the_comparison():
    machine = Machine(quiet)
    looks = iter([True, True] + [False] * 10_000)  # a short task twice, then free again
    policy = _policy(machine, cores_taken=lambda extra: next(looks))
    counts = machine.run(policy, 500)
    assert counts.index(2) <= parallel.SETTLE + 1 + parallel.WINDOW + parallel.VETO_STEPS
    assert policy.choice == 2


def test_running_tasks_decide_whether_the_cores_are_taken(monkeypatch):
    monkeypatch.setattr(parallel.os, "cpu_count", lambda: 2)
    monkeypatch.setattr(parallel, "our_running_tasks", lambda: 1)
    for running, taken in ((1, False), (2, True), (3, True)):
        monkeypatch.setattr(parallel, "running_tasks", lambda running=running: running)
        assert parallel.other_processes_take_cores(1) is taken
    monkeypatch.setattr(parallel, "running_tasks", lambda: 2)
    monkeypatch.setattr(parallel, "our_running_tasks", lambda: 2)  # our idle thread spins
    assert parallel.other_processes_take_cores(1) is False
    monkeypatch.setattr(parallel, "running_tasks", lambda: None)
    assert parallel.other_processes_take_cores(1) is False  # cannot tell


def test_running_tasks_read_the_machine():
    running, ours = parallel.running_tasks(), parallel.our_running_tasks()
    assert running is None or running >= 1  # this process runs
    assert ours is None or ours >= 1


def test_small_swarms_run_on_one_thread_without_a_clock():
    machine = Machine(quiet)
    reads = []
    policy = ThreadPolicy(
        parallel.MIN_PARALLEL_AGENTS - 1,
        clock=lambda: reads.append(1) or 0.0,
        apply=machine.apply,
        most=2,
    )
    machine.run(policy, 500)
    assert set(machine.applied) == {1}
    assert not reads
    assert policy.steps_at == {1: 500}


def test_one_core_means_one_thread():
    machine = Machine(quiet)
    policy = ThreadPolicy(
        1024, clock=machine.clock, apply=machine.apply, most=1, cores_taken=lambda extra: True
    )
    machine.run(policy, 500)
    assert set(machine.applied) == {1}
    assert policy.decisions == []


def test_three_cores_also_try_one_fewer():
    def cost(n: int, step: int) -> float:
        return {1: 1.0e-3, 2: 0.6e-3, 3: 2.0e-3}[n]  # one of three cores busy

    machine = Machine(cost)
    policy = ThreadPolicy(
        1024, clock=machine.clock, apply=machine.apply, most=3, cores_taken=lambda extra: False
    )
    machine.run(policy, 20_000)
    assert policy.choice == 2
    assert policy.steps_at[2] > 0.95 * 20_000


def test_a_pinned_thread_is_left_alone():
    result = {}

    def run() -> None:
        parallel.set_threads(1)
        machine = Machine(lambda n, step: 1.0e-3)
        policy = _policy(machine)
        machine.run(policy, 100)
        result["applied"], result["steps_at"] = machine.applied, dict(policy.steps_at)

    worker = threading.Thread(target=run)
    worker.start()
    worker.join()
    assert result == {"applied": [], "steps_at": {1: 100}}


def test_auto_threads_sets_the_most_the_policy_may_choose():
    assert parallel.auto_threads(1) == 1
    assert parallel.max_threads() == 1
    assert not parallel.is_pinned()
    assert parallel.auto_threads() == parallel.max_threads() >= 1
    with pytest.raises(ValueError, match="threads"):
        parallel.auto_threads(0)


def test_thread_setting_gives_the_setting_back():
    before = (parallel.is_pinned(), parallel.max_threads(), parallel.threads())
    with parallel.thread_setting():
        parallel.set_threads(1)
        assert parallel.is_pinned() and parallel.threads() == 1
    assert (parallel.is_pinned(), parallel.max_threads(), parallel.threads()) == before


def test_the_policy_needs_a_window_of_three_steps():
    with pytest.raises(ValueError, match="window"):
        ThreadPolicy(1024, window=2)


# ------------------------------------------------------------------ swarmlab bench --contention


def test_the_busy_process_stops_with_its_block_or_by_itself():
    from server.engine_bench import busy_core

    with busy_core() as spinner:
        assert spinner.poll() is None  # spinning
    assert spinner.poll() is not None
    with busy_core(max_seconds=0.0) as spinner:
        assert spinner.wait(timeout=60) == 0  # its own time limit


def test_contention_rows_time_each_setting_quiet_and_busy():
    from contextlib import nullcontext

    from server.engine_bench import contention_row

    loads = []

    def busy():
        loads.append("busy")
        return nullcontext()

    row = contention_row("vasarhelyi", "point_mass", 200, 0.05, repeat=2, fixed=2, busy=busy)
    assert loads == ["busy", "busy"]  # once per repeat, the three settings inside
    assert set(row["rtf"]) == {"quiet", "busy"}
    for load in ("quiet", "busy"):
        assert set(row["rtf"][load]) == {"1", "2", "policy"}
        assert all(rtf > 0 for rtf in row["rtf"][load].values())
        steps = row["steps_at_threads"][load]
        assert steps["1"] == {"1": 5} and sum(steps["policy"].values()) == 5
    assert row["steps"] == 5


def test_bench_contention_prints_both_tables(capsys):
    from server.cli import main

    args = ["bench", "--contention", "--agents", "200", "--duration", "0.05"]
    assert main([*args, "--algorithm", "vasarhelyi"]) == 0
    out = capsys.readouterr().out
    assert "one core busy" in out and "policy / 1 thread" in out
    assert main([*args, "--parts"]) == 2
    assert "--contention" in capsys.readouterr().err


def test_the_decisions_kept_are_bounded():
    machine = Machine(quiet)
    policy = _policy(machine, first_interval=1, max_interval=1, budget=1.0)
    machine.run(policy, 40_000)
    assert len(policy.decisions) > parallel.KEPT_DECISIONS
    assert len(policy.decisions) <= 2 * parallel.KEPT_DECISIONS
