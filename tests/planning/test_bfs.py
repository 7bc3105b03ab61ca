"""Tests for vorl_trl.planning.bfs: both backends against a plain deque BFS."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from vorl_trl.planning import UNREACHABLE, bfs_reference, distance_at, distance_fields

BACKENDS = ["numba", "torch"]


def _expected(free: torch.Tensor, sources: torch.Tensor, valid: torch.Tensor | None) -> np.ndarray:
    """[B, K, H, W] int32 from bfs_reference, UNREACHABLE for invalid sources."""
    B, H, W = free.shape
    K = sources.shape[1]
    out = np.full((B, K, H, W), UNREACHABLE, dtype=np.int32)
    free_np = free.numpy()
    for b in range(B):
        for k in range(K):
            if valid is None or bool(valid[b, k]):
                r, c = (int(x) for x in sources[b, k])
                out[b, k] = bfs_reference(free_np[b], (r, c))
    return out


def _random_case(
    gen: torch.Generator, B: int, K: int, H: int, W: int, p_occ: float
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    free = torch.rand(B, H, W, generator=gen) >= p_occ
    rows = torch.randint(0, H, (B, K), generator=gen)
    cols = torch.randint(0, W, (B, K), generator=gen)
    sources = torch.stack([rows, cols], dim=-1)
    valid = torch.rand(B, K, generator=gen) < 0.8
    # invalid sources may carry garbage coordinates
    sources[~valid] = -7
    return free, sources, valid


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize(
    ("B", "K", "H", "W", "p_occ"),
    [
        (1, 1, 5, 5, 0.0),
        (3, 4, 8, 13, 0.2),
        (2, 5, 17, 6, 0.35),
        (4, 3, 12, 12, 0.5),
        (2, 2, 1, 9, 0.1),
        (2, 3, 30, 23, 0.3),
    ],
)
def test_distance_fields__matches_reference_bfs_on_random_maps(backend, B, K, H, W, p_occ):
    gen = torch.Generator().manual_seed(1000 * B + 100 * K + H * W)
    free, sources, valid = _random_case(gen, B, K, H, W, p_occ)
    got = distance_fields(free, sources, valid, backend=backend)
    assert got.shape == (B, K, H, W)
    assert got.dtype == torch.int32
    np.testing.assert_array_equal(got.numpy(), _expected(free, sources, valid))


@settings(max_examples=30, deadline=None)
@given(
    data=st.data(),
    B=st.integers(1, 3),
    K=st.integers(1, 3),
    H=st.integers(1, 9),
    W=st.integers(1, 9),
)
def test_distance_fields__backends_agree_with_reference_property(data, B, K, H, W):
    free_list = data.draw(
        st.lists(st.booleans(), min_size=B * H * W, max_size=B * H * W), label="free"
    )
    free = torch.tensor(free_list, dtype=torch.bool).reshape(B, H, W)
    rows = data.draw(st.lists(st.integers(0, H - 1), min_size=B * K, max_size=B * K))
    cols = data.draw(st.lists(st.integers(0, W - 1), min_size=B * K, max_size=B * K))
    sources = torch.stack([torch.tensor(rows), torch.tensor(cols)], dim=-1).reshape(B, K, 2)
    valid_list = data.draw(st.lists(st.booleans(), min_size=B * K, max_size=B * K))
    valid = torch.tensor(valid_list, dtype=torch.bool).reshape(B, K)
    want = _expected(free, sources, valid)
    for backend in BACKENDS:
        got = distance_fields(free, sources, valid, backend=backend)
        np.testing.assert_array_equal(got.numpy(), want, err_msg=backend)


@pytest.mark.parametrize("backend", BACKENDS)
def test_distance_fields__source_on_obstacle_expands_into_free_neighbours(backend):
    free = torch.ones(1, 3, 3, dtype=torch.bool)
    free[0, 1, 1] = False
    got = distance_fields(free, torch.tensor([[[1, 1]]]), backend=backend)[0, 0]
    want = torch.tensor([[2, 1, 2], [1, 0, 1], [2, 1, 2]], dtype=torch.int32)
    assert torch.equal(got, want)


@pytest.mark.parametrize("backend", BACKENDS)
def test_distance_fields__obstacles_are_not_entered(backend):
    free = torch.ones(1, 3, 3, dtype=torch.bool)
    free[0, 0, 1] = False
    got = distance_fields(free, torch.tensor([[[0, 0]]]), backend=backend)[0, 0]
    assert int(got[0, 1]) == UNREACHABLE
    assert int(got[0, 2]) == 4  # around the wall: (0,0)->(1,0)->(1,1)->(1,2)->(0,2)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("is_free", [True, False])
def test_distance_fields__one_by_one_map(backend, is_free):
    free = torch.full((1, 1, 1), is_free)
    got = distance_fields(free, torch.zeros(1, 1, 2, dtype=torch.long), backend=backend)
    assert got.tolist() == [[[[0]]]]


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("source_free", [True, False])
def test_distance_fields__fully_blocked_map_reaches_only_the_source(backend, source_free):
    free = torch.zeros(2, 6, 7, dtype=torch.bool)
    sources = torch.tensor([[[2, 3]], [[5, 0]]])
    if source_free:
        free[0, 2, 3] = True
        free[1, 5, 0] = True
    got = distance_fields(free, sources, backend=backend)
    for b, (r, c) in enumerate([(2, 3), (5, 0)]):
        want = torch.full((6, 7), UNREACHABLE, dtype=torch.int32)
        want[r, c] = 0
        assert torch.equal(got[b, 0], want)


@pytest.mark.parametrize("backend", BACKENDS)
def test_distance_fields__invalid_and_out_of_bounds_sources_are_all_unreachable(backend):
    free = torch.ones(1, 4, 5, dtype=torch.bool)
    sources = torch.tensor([[[1, 1], [1, 1], [-1, 0], [4, 0], [0, 5]]])
    valid = torch.tensor([[True, False, True, True, True]])
    got = distance_fields(free, sources, valid, backend=backend)
    assert int(got[0, 0, 1, 1]) == 0
    assert bool((got[0, 1:] == UNREACHABLE).all())


@pytest.mark.parametrize("backend", BACKENDS)
def test_distance_fields__long_serpentine_path_crosses_many_check_chunks(backend):
    # Walls on every other row, each with one gap alternating sides: one long corridor.
    H, W = 15, 11
    free = torch.ones(1, H, W, dtype=torch.bool)
    for r in range(1, H, 2):
        free[0, r, :] = False
        free[0, r, W - 1 if (r // 2) % 2 == 0 else 0] = True
    got = distance_fields(free, torch.tensor([[[0, 0]]]), backend=backend)
    want = bfs_reference(free[0].numpy(), (0, 0))
    # 8 corridor rows of W - 1 steps, 7 gaps of 2 steps: 94 steps, ~6 check chunks of 16
    assert want[H - 1, 0] == (H // 2 + 1) * (W - 1) + 2 * (H // 2)
    np.testing.assert_array_equal(got[0, 0].numpy(), want)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("max_iters", [0, 1, 3, 7])
def test_distance_fields__max_iters_caps_the_radius(backend, max_iters):
    gen = torch.Generator().manual_seed(7)
    free, sources, valid = _random_case(gen, 2, 3, 10, 12, 0.25)
    want = _expected(free, sources, valid)
    want[want > max_iters] = UNREACHABLE
    got = distance_fields(free, sources, valid, backend=backend, max_iters=max_iters)
    np.testing.assert_array_equal(got.numpy(), want)


def test_distance_fields__auto_and_noncontiguous_inputs_match_numba():
    gen = torch.Generator().manual_seed(3)
    free = (torch.rand(2, 9, 11, generator=gen) > 0.3).transpose(1, 2)  # [2, 11, 9], strided
    sources = torch.stack(
        [torch.randint(0, 11, (3, 2), generator=gen), torch.randint(0, 9, (3, 2), generator=gen)],
        dim=-1,
    ).transpose(0, 1)  # [2, 3, 2], strided
    want = _expected(free.contiguous(), sources.contiguous(), None)
    for backend in ["auto", *BACKENDS]:
        got = distance_fields(free, sources, backend=backend)
        np.testing.assert_array_equal(got.numpy(), want, err_msg=backend)


@pytest.mark.parametrize("backend", BACKENDS)
def test_distance_fields__no_sources_gives_empty_result(backend):
    free = torch.ones(2, 4, 4, dtype=torch.bool)
    got = distance_fields(free, torch.zeros(2, 0, 2, dtype=torch.long), backend=backend)
    assert got.shape == (2, 0, 4, 4)
    assert got.dtype == torch.int32


def test_distance_fields__rejects_bad_arguments():
    free = torch.ones(1, 3, 3, dtype=torch.bool)
    src = torch.zeros(1, 1, 2, dtype=torch.long)
    with pytest.raises(ValueError, match="backend"):
        distance_fields(free, src, backend="cuda-magic")
    with pytest.raises(ValueError, match="sources"):
        distance_fields(free, torch.zeros(2, 1, 2, dtype=torch.long))
    with pytest.raises(ValueError, match="valid"):
        distance_fields(free, src, torch.ones(1, 2, dtype=torch.bool))
    with pytest.raises(ValueError, match="free"):
        distance_fields(free[0], src)


def test_distance_at__gathers_field_values_at_cells():
    gen = torch.Generator().manual_seed(11)
    B, K, H, W, M = 3, 2, 6, 8, 5
    fields = torch.randint(0, 100, (B, K, H, W), generator=gen, dtype=torch.int32)
    cells = torch.stack(
        [torch.randint(0, H, (B, M), generator=gen), torch.randint(0, W, (B, M), generator=gen)],
        dim=-1,
    )
    got = distance_at(fields, cells)
    assert got.shape == (B, K, M)
    assert got.dtype == torch.int32
    for b in range(B):
        for k in range(K):
            for m in range(M):
                r, c = (int(x) for x in cells[b, m])
                assert got[b, k, m] == fields[b, k, r, c]


def test_distance_at__out_of_bounds_cells_are_unreachable():
    fields = torch.zeros(1, 2, 3, 4, dtype=torch.int32)
    cells = torch.tensor([[[0, 0], [-1, 0], [3, 0], [0, 4], [2, 3]]])
    got = distance_at(fields, cells)
    assert got.tolist() == [[[0, UNREACHABLE, UNREACHABLE, UNREACHABLE, 0]] * 2]


def test_bfs_reference__open_map_gives_manhattan_distance():
    got = bfs_reference(np.ones((4, 6), dtype=bool), (1, 2))
    rows, cols = np.indices((4, 6))
    np.testing.assert_array_equal(got, np.abs(rows - 1) + np.abs(cols - 2))
    assert got.dtype == np.int32


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 10_000), radius=st.integers(0, 4), p_occ=st.sampled_from([0.0, 0.3, 0.6])
)
def test_window_distances__backends_equal_the_bounded_reference(seed, radius, p_occ):
    from vorl_trl.planning.bfs import window_distances

    gen = torch.Generator().manual_seed(seed)
    free, sources, valid = _random_case(gen, 3, 4, 7, 9, p_occ)
    sources = sources.clamp_min(0)  # window_distances takes on-grid sources
    S = 2 * radius + 1
    ref = _expected(free, sources, valid)  # [B, K, H, W]
    want = np.full((3, 4, S, S), UNREACHABLE, dtype=np.int32)
    for b in range(3):
        for k in range(4):
            r0, c0 = (int(x) for x in sources[b, k])
            for a in range(S):
                for c in range(S):
                    r, cc = r0 + a - radius, c0 + c - radius
                    if 0 <= r < 7 and 0 <= cc < 9 and ref[b, k, r, cc] <= radius:
                        want[b, k, a, c] = ref[b, k, r, cc]
    for backend in BACKENDS:
        got = window_distances(free, sources, valid, radius, backend=backend)
        assert got.dtype == torch.int32
        np.testing.assert_array_equal(got.numpy(), want, err_msg=backend)
