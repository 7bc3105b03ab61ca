"""Smoke test of `vorl-bench --mode allocation` on a tiny world."""

from __future__ import annotations

import json

from vorl_trl.cli.bench import main


def test_bench_allocation__prints_the_split_as_json(capsys):
    args = "--mode allocation --size 12 --robots 3 --dynamic 1 --batch 2 --warmup 3 --repeats 1"
    main(args.split())
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["mode"] == "allocation" and result["allocator"] == "coupled"
    for part in ("round", "plan"):
        total, bfs = result[f"{part}_ms"], result[f"{part}_bfs_ms"]
        assert 0 <= bfs <= total and result[f"{part}_rest_ms"] == round(total - bfs, 3)
