"""Hand-computed joint steps: every clause of SPEC's one-step rule."""

import numpy as np
import pytest
from conftest import make

from gnncoord.dynamics import (
    InvalidActionError,
    action_mask,
    decode_states,
    encode_states,
    joint_step,
    replay,
)


def outcome(inst, positions, actions):
    out = joint_step(inst, np.array(positions), np.array(actions))
    return out.next_positions.tolist(), out.agent_costs.tolist(), int(out.cc), int(out.rc), out.invalid.tolist()


def star():
    """Hub 0 with risky spokes 0-1 and 0-2 (cost 3, reduced 1) supportable from 0 and from 3."""
    return make(5, [(0, 1, 3.0), (0, 2, 3.0), (0, 3, 1.0), (3, 4, 1.0)],
                [(0, 1, 1.0, (0, 3)), (0, 2, 1.0, (0, 3))], starts=(0, 0, 3), goals=(1, 2, 4))


def test_unsupported_risky_move_pays_nominal(path4):
    assert outcome(path4, [1, 0], [2, 0]) == ([2, 0], [2.0, 0.0], 0, 1, [False, False])


def test_supported_move_by_endpoint(path4):
    assert outcome(path4, [1, 1], [2, 4]) == ([2, 1], [0.5, 0.0], 1, 0, [False, False])


def test_support_from_non_endpoint_node(path4):
    # node 0 is a support node of {1, 2} without being one of its endpoints
    assert outcome(path4, [1, 0], [2, 4]) == ([2, 0], [0.5, 0.0], 1, 0, [False, False])


def test_support_from_a_node_outside_the_support_set(path4):
    # node 3 is not in Z_{1,2}: the support step is paid for nothing
    inst = make(4, [(0, 1, 1.0), (1, 2, 2.0), (2, 3, 1.0)], [(1, 2, 0.5, (1, 0))], support_cost=0.25)
    assert outcome(inst, [1, 3], [2, 4]) == ([2, 3], [2.0, 0.25], 0, 1, [False, False])


def test_one_supporter_covers_two_movers():
    inst = star()
    nxt, costs, cc, rc, _ = outcome(inst, [0, 0, 3], [1, 2, 5])
    assert (nxt, costs, cc, rc) == ([1, 2, 3], [1.0, 1.0, 0.0], 2, 0)


def test_supported_flags_name_the_movers_that_paid_the_reduced_cost(path4):
    out = joint_step(star(), np.array([[0, 0, 3], [0, 0, 3]]), np.array([[1, 2, 5], [1, 0, 3]]))
    # row 0: agent 2 supports from node 3 and covers both crossings; row 1: nobody supports
    assert out.supported.tolist() == [[True, True, False], [False, False, False]]
    assert out.supported.sum(axis=-1).tolist() == out.cc.tolist() == [2, 0] and out.rc.tolist() == [0, 1]
    assert not joint_step(path4, np.array([1, 1]), np.array([0, 4])).supported.any()  # a plain move


def test_two_supporters_for_one_mover_pay_both_support_costs():
    inst = make(3, [(0, 1, 2.0), (1, 2, 1.0)], [(0, 1, 0.5, (0, 2))], support_cost=0.3,
                starts=(0, 0, 2), goals=(2, 2, 2))
    nxt, costs, cc, rc, _ = outcome(inst, [0, 0, 2], [1, 3, 3])
    assert nxt == [1, 0, 2] and costs == pytest.approx([0.5, 0.3, 0.3]) and (cc, rc) == (1, 0)


def test_agent_cannot_support_itself():
    # alone, an agent that supports does not move; its next move is then unsupported
    inst = make(2, [(0, 1, 2.0)], [(0, 1, 0.5, (0, 1))], support_cost=0.1, starts=(0,), goals=(1,))
    assert outcome(inst, [0], [2]) == ([0], [0.1], 0, 0, [False])
    assert outcome(inst, [0], [1]) == ([1], [2.0], 0, 1, [False])


def test_positive_support_cost_is_paid_even_when_it_helps(path4):
    inst = make(4, [(0, 1, 1.0), (1, 2, 2.0), (2, 3, 1.0)], [(1, 2, 0.5, (1, 0))], support_cost=0.7)
    assert outcome(inst, [1, 1], [2, 4]) == ([2, 1], [0.5, 0.7], 1, 0, [False, False])


def test_simultaneous_moves_are_independent_and_unsupported(path4):
    # both cross the risky edge at once: nobody supports, both pay nominal
    assert outcome(path4, [1, 1], [2, 2]) == ([2, 2], [2.0, 2.0], 0, 2, [False, False])
    # two moves in opposite directions over a normal edge
    assert outcome(path4, [0, 1], [1, 0]) == ([1, 0], [1.0, 1.0], 0, 0, [False, False])


def test_stay_is_free_and_supporting_a_normal_edge_does_nothing(path4):
    inst = make(4, [(0, 1, 1.0), (1, 2, 2.0), (2, 3, 1.0)], [(1, 2, 0.5, (1, 0))], support_cost=0.2)
    assert outcome(inst, [0, 1], [1, 1]) == ([1, 1], [1.0, 0.0], 0, 0, [False, False])
    assert outcome(inst, [2, 1], [3, 4]) == ([3, 1], [1.0, 0.2], 0, 0, [False, False])


def test_invalid_action_stays_for_free_and_is_flagged(path4):
    assert outcome(path4, [0, 1], [3, 7]) == ([0, 1], [0.0, 0.0], 0, 0, [True, True])
    assert outcome(path4, [0, 1], [-1, 1]) == ([0, 1], [0.0, 0.0], 0, 0, [True, False])


def test_batched_step_equals_row_by_row(path4):
    rng = np.random.default_rng(0)
    pos = rng.integers(0, 4, size=(64, 2))
    act = rng.integers(0, 5, size=(64, 2))
    batch = joint_step(path4, pos, act)
    for i in range(64):
        one = joint_step(path4, pos[i], act[i])
        assert np.array_equal(batch.next_positions[i], one.next_positions)
        assert np.allclose(batch.agent_costs[i], one.agent_costs)
        assert batch.cc[i] == one.cc and batch.rc[i] == one.rc


def test_action_mask(path4):
    mask = action_mask(path4, np.array([0, 2]))
    assert mask.tolist() == [[True, True, False, False, True], [False, True, True, True, True]]


def test_replay_counts_and_reaching(path4):
    plan = [[1, 1], [2, 4], [3, 2], [3, 3]]
    rep = replay(path4, plan)
    # 1 + 1, then 0.5 supported, then 1 + 2 (agent 1 crosses alone, unsupported), then 1
    assert rep.cost == pytest.approx(6.5) and rep.cc == 1 and rep.rc == 1 and rep.reached
    assert rep.positions[-1].tolist() == [3, 3] and rep.steps == 4
    assert not replay(path4, plan[:2]).reached


def test_replay_strict_names_step_and_agent(path4):
    with pytest.raises(InvalidActionError, match="step 1: agent 0"):
        replay(path4, [[1, 0], [3, 0]])
    assert replay(path4, [[1, 0], [3, 0]], strict=False).invalid == 1


def test_state_encoding_round_trip():
    pos = np.array([[0, 3, 2], [4, 4, 0]])
    assert np.array_equal(decode_states(encode_states(pos, 5), 5, 3), pos)


def test_graph_without_edges_only_allows_staying():
    inst = make(2, [], starts=(0, 1), goals=(0, 1))
    assert outcome(inst, [0, 1], [0, 2]) == ([0, 1], [0.0, 0.0], 0, 0, [False, False])
    assert outcome(inst, [0, 1], [1, 1])[4] == [True, False]
