"""Sharding: --shard i/N takes every N-th run; a Slurm job array picks the same runs as the matching --shard."""

import pytest

from ablate_helpers import FakeProfiler, write_grid
from gnv2.ablate.api import ablate
from gnv2.ablate.plan import parse_shard, select_shard, shard_from_env
from gnv2.ablate.profiles import ProfileCache
from gnv2.utils.errors import UserError

SEVEN = "name: s\nrows: [" + ", ".join(f"m{i}" for i in range(7)) + "]\n"


def test_parse_shard():
    assert parse_shard("2/4") == (2, 4)
    assert parse_shard(" 1 / 1 ") == (1, 1)
    for bad in ("0/3", "4/3", "a/b", "3", "1/0", "-1/2"):
        with pytest.raises(UserError, match="shard"):
            parse_shard(bad)


@pytest.mark.parametrize("n", [1, 2, 3, 5, 8])
def test_shards_are_disjoint_every_nth_and_cover_the_grid(n):
    runs = list(range(7))
    parts = [select_shard(runs, (i, n)) for i in range(1, n + 1)]
    assert sorted(x for p in parts for x in p) == runs
    for i, p in enumerate(parts, 1):
        assert p == [r for k, r in enumerate(runs) if k % n == i - 1]


@pytest.mark.parametrize("env, expected", [
    ({}, None),
    ({"SLURM_ARRAY_TASK_ID": "0", "SLURM_ARRAY_TASK_COUNT": "4", "SLURM_ARRAY_TASK_MIN": "0"}, (1, 4)),
    ({"SLURM_ARRAY_TASK_ID": "3", "SLURM_ARRAY_TASK_COUNT": "4", "SLURM_ARRAY_TASK_MIN": "0"}, (4, 4)),
    ({"SLURM_ARRAY_TASK_ID": "4", "SLURM_ARRAY_TASK_COUNT": "4", "SLURM_ARRAY_TASK_MIN": "1"}, (4, 4)),
    ({"SLURM_ARRAY_TASK_ID": "16", "SLURM_ARRAY_TASK_COUNT": "3", "SLURM_ARRAY_TASK_MIN": "10",
      "SLURM_ARRAY_TASK_STEP": "3"}, (3, 3)),
])
def test_shard_from_slurm_env(env, expected):
    assert shard_from_env(env) == expected


@pytest.mark.parametrize("env", [
    {"SLURM_ARRAY_TASK_ID": "5", "SLURM_ARRAY_TASK_COUNT": "4", "SLURM_ARRAY_TASK_MIN": "1"},
    {"SLURM_ARRAY_TASK_ID": "2"},
    {"SLURM_ARRAY_TASK_ID": "x", "SLURM_ARRAY_TASK_COUNT": "2"},
])
def test_bad_slurm_env_is_a_user_error(env):
    with pytest.raises(UserError, match="SLURM_ARRAY_TASK"):
        shard_from_env(env)


def _taken(tmp_path, name, **kw):
    grid = write_grid(tmp_path / "seven.yaml", SEVEN)
    result = ablate(grid, out=tmp_path / name, profile_only=True, profiles=ProfileCache(profiler=FakeProfiler()),
                    log=lambda *_: None, **kw)
    return set(result["outcomes"]), result


@pytest.mark.parametrize("low", [0, 1])
def test_slurm_array_takes_the_same_rows_as_the_matching_shard(tmp_path, monkeypatch, low):
    n = 3
    seen = []
    for i in range(1, n + 1):
        monkeypatch.setenv("SLURM_ARRAY_TASK_ID", str(low + i - 1))
        monkeypatch.setenv("SLURM_ARRAY_TASK_COUNT", str(n))
        monkeypatch.setenv("SLURM_ARRAY_TASK_MIN", str(low))
        by_env, result = _taken(tmp_path, f"env{i}")
        assert result["shard"] == (i, n)
        monkeypatch.delenv("SLURM_ARRAY_TASK_ID")
        by_flag, _ = _taken(tmp_path, f"flag{i}", shard=f"{i}/{n}")
        assert by_env == by_flag
        assert by_env == {f"s-m{k}-s0" for k in range(7) if k % n == i - 1}
        seen.append(by_env)
    assert set().union(*seen) == {f"s-m{k}-s0" for k in range(7)}


def test_shard_flag_beats_slurm_env(tmp_path, monkeypatch):
    monkeypatch.setenv("SLURM_ARRAY_TASK_ID", "0")
    monkeypatch.setenv("SLURM_ARRAY_TASK_COUNT", "2")
    taken, result = _taken(tmp_path, "both", shard="2/2")
    assert result["shard"] == (2, 2) and taken == {"s-m1-s0", "s-m3-s0", "s-m5-s0"}


def test_cli_reads_the_slurm_array(tmp_path, monkeypatch, capsys):
    """Through `gnv2 ablate` itself (real profiler; every row is yolov8n, so it is measured once)."""
    from gnv2.cli import main

    rows = ", ".join(f"{{model: yolov8n, label: r{k}, overrides: {{lr0: 0.0{k + 1}}}}}" for k in range(5))
    grid = write_grid(tmp_path / "five.yaml", f"name: five\ntrain: {{imgsz: 64}}\nrows: [{rows}]\n")
    monkeypatch.setenv("SLURM_ARRAY_TASK_ID", "2")
    monkeypatch.setenv("SLURM_ARRAY_TASK_COUNT", "3")
    monkeypatch.setenv("SLURM_ARRAY_TASK_MIN", "1")
    assert main(["ablate", "--grid", str(grid), "--profile-only", "--out", str(tmp_path / "o"), "--no-latency"]) == 0
    made = sorted(p.name for p in (tmp_path / "o").iterdir() if (p / "row.json").is_file())
    assert made == ["five-r1-s0", "five-r4-s0"]  # rows 2 and 5: every 3rd from the 2nd
    assert len(list((tmp_path / "o" / "_profiles").iterdir())) == 1
