"""Work limits (SPEC section 7): a budget in the method's own unit that makes a run a function of the
instance, the seed and the limit, on any machine and engine."""

from __future__ import annotations

import json

import pytest

from gnncoord.cli import main
from gnncoord.families import generate_family
from gnncoord.methods import WORK_UNITS, BudgetExceeded, solve
from gnncoord.solvers.anytime import Incumbent

#: Result fields and stats that measure time; everything else must repeat exactly under a work limit.
TIMING = {"time_s", "time_to_best_s", "trace", "import_s", "phase_end_s", "build_s", "solves", "load_s", "greedy_s",
          "lns_phase_end_s"}


def answer(result) -> dict:
    out = {k: v for k, v in result.to_dict().items() if k not in TIMING}
    out["stats"] = {k: v for k, v in result.stats.items() if k not in TIMING}
    return out


@pytest.fixture(scope="module")
def crowd():
    return generate_family("roadmap", 60, 12, seed=4)


@pytest.mark.parametrize("method, limit", [("subteam", 40), ("alns", 40), ("focal", 3000)])
def test_a_work_limit_alone_gives_the_same_answer_twice_and_is_kept(crowd, method, limit):
    first, second = (solve(crowd, method, work_limit=limit) for _ in range(2))
    assert answer(first) == answer(second)
    assert first.stats["work_unit"] == WORK_UNITS[method] and first.stats["time_limit_s"] is None
    assert 0 < first.stats["work_used"] <= limit


@pytest.mark.parametrize("method, small, large", [("subteam", 10, 60), ("alns", 130, 200), ("focal", 200, 5000)])
def test_more_work_never_gives_a_dearer_plan(crowd, method, small, large):
    # the run under the larger limit is the smaller one's run continued: same steps, then more
    assert solve(crowd, method, work_limit=large).cost <= solve(crowd, method, work_limit=small).cost + 1e-9


def test_mip_under_deterministic_time_repeats_exactly():
    inst = generate_family("grid", 20, 3, seed=1)
    first, second = (solve(inst, "mip", work_limit=1.5, seed=2) for _ in range(2))
    assert answer(first) == answer(second)
    assert 0 < first.stats["work_used"]


def test_the_work_limit_stops_the_incumbent_and_a_time_limit_still_applies():
    inst = generate_family("roadmap", 20, 2, seed=0)
    work = Incumbent(inst, "subteam", None, work_limit=3)
    assert not work.expired() and not work.timed()
    work.spend(3)
    assert work.expired() and work.work_left() == 0
    both = Incumbent(inst, "subteam", 5.0, work_limit=1e9)
    assert both.timed() and both.time_limit == 5.0 and not both.expired()


def test_solve_rows_under_a_work_limit_are_the_same_in_one_process_and_on_two(tmp_path, capsys, crowd):
    path = tmp_path / "two.jsonl"
    path.write_text("\n".join(json.dumps(generate_family("grid", 40, 6, seed=s).to_dict()) for s in (1, 2)) + "\n")

    def rows(*extra):
        assert main(["solve", str(path), "--method", "subteam", "--work-limit", "30", "--json", *extra]) == 0
        out = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
        for row in out:
            for key in TIMING:
                row.pop(key, None)
                row["stats"].pop(key, None)
        return out

    assert rows() == rows("--workers", "2")


def test_a_method_without_a_work_unit_refuses_the_flag(tmp_path, capsys, crowd):
    path = tmp_path / "one.json"
    path.write_text(json.dumps(crowd.to_dict()))
    assert main(["solve", str(path), "--method", "jsg", "--work-limit", "10"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and "--work-limit" in err[0]
    assert main(["solve", str(path), "--method", "subteam", "--work-limit", "0"]) == 2
    assert "--work-limit" in capsys.readouterr().err


def test_astar_under_a_work_limit_proves_the_same_optimum_or_fails_the_same_way():
    inst = generate_family("roadmap", 30, 3, seed=5)
    exact = solve(inst, "astar")
    assert exact.stats["expanded"] > 50  # enough search for a small limit to stop it
    roomy = solve(inst, "astar", work_limit=10**7)
    assert roomy.optimal and roomy.cost == exact.cost and roomy.plan == exact.plan
    failures = []
    for _ in range(2):
        with pytest.raises(BudgetExceeded, match="work budget of 50 node expansions") as caught:
            solve(inst, "astar", work_limit=50)
        failures.append(caught.value.lower_bound)
    assert failures[0] == failures[1] and failures[0] <= exact.cost + 1e-9


@pytest.mark.parametrize("search, limit", [("lns", 30), ("sample", 120), ("beam", 200)])
def test_the_policy_under_a_work_limit_repeats_exactly_and_keeps_it(crowd, search, limit):
    from gnncoord.policy.solver import WORK_UNIT

    first, second = (solve(crowd, "gnn", search=search, work_limit=limit, seed=1) for _ in range(2))
    assert answer(first) == answer(second) and first.plan == second.plan
    assert first.stats["work_unit"] == WORK_UNITS["gnn"] == WORK_UNIT
    assert 0 < first.stats["work_used"] <= limit
    assert first.cost <= solve(crowd, "naive").cost + 1e-9


def test_a_policy_work_limit_too_small_for_a_decode_step_answers_naively(crowd):
    # the greedy decode's share of 1 unit buys no step: the answer is the naive plan, found without decoding
    result = solve(crowd, "gnn", search="lns", work_limit=1)
    assert result.stats["work_used"] <= 1 and result.cost <= solve(crowd, "naive").cost + 1e-9
