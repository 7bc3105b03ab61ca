"""`vorl-bench --mode allocation` on a tiny world, and the stopwatch that splits its times."""

from __future__ import annotations

import json
from types import SimpleNamespace

import pytest

from vorl_trl.cli.bench import main
from vorl_trl.errors import ConfigError
from vorl_trl.evaluation.benchmarks import bench_allocation
from vorl_trl.timing import Stopwatch, timed


def test_bench_allocation__times_the_bfs_of_the_round_and_of_the_planner(capsys):
    args = "--mode allocation --size 12 --robots 3 --dynamic 1 --batch 2 --warmup 3 --repeats 1"
    main(args.split())
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["mode"] == "allocation" and result["allocator"] == "coupled"
    for part in ("round", "plan"):  # both search the map: a BFS that is not timed reads as 0
        total, bfs = result[f"{part}_ms"], result[f"{part}_bfs_ms"]
        assert 0 < bfs <= total, result
    assert 0 < result["due_fraction"] <= 1  # the warm-up ran the loop's steps


def test_bench_allocation__refuses_an_allocator_without_frontier_rounds():
    with pytest.raises(ConfigError, match="'nearest' is not one of"):
        bench_allocation(12, 2, 0, 1, "nearest", 1, 1, "cpu")


def test_stopwatch__counts_timed_calls_once_and_only_while_active(monkeypatch):
    import vorl_trl.timing

    clock = [0.0]  # a fake perf_counter: the test reads no real time (none under load)
    monkeypatch.setattr(vorl_trl.timing, "time", SimpleNamespace(perf_counter=lambda: clock[0]))

    @timed("nap")
    def nap(seconds: float, inner: bool = False) -> None:
        clock[0] += seconds
        if inner:
            nap(seconds)  # nested: inside the outer call's time

    nap(0.01)  # no stopwatch: nothing counted anywhere
    with Stopwatch() as watch:
        nap(0.02, inner=True)
    nap(0.05)  # after the stopwatch: not counted
    assert watch.seconds["nap"] == pytest.approx(0.04) and set(watch.seconds) == {"nap"}
