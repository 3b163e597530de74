"""The paper's complexity figures (GNV2, Tables 3-6) and the public YOLOv10 figures, measured by profile_model at
640x640 exactly as `gnv2 profile --all --nc 2 --json` reports them; deltas are against yolov8s."""

import argparse

import pytest

from gnv2 import build_model
from gnv2.ablate.grid import PAPER_GRID, load_grid
from gnv2.models.profile import count_params, profile_model
from zoo_testing import one_torch_thread  # noqa: F401

# Public definitions (thop, 640, eval mode, unfused): params at nc=80 and nc=2, GFLOPs at nc=80.
YOLOV10 = {"yolov10n": (2_775_520, 2_707_820, 8.740), "yolov10s": (8_128_272, 8_067_900, 25.110)}

# GNV2 paper: (Δparams %, ΔGFLOPs %, Δsize %) against YOLOv8s. The same layers give the same parameter
# count, so params hold to 0.05 points (the paper's rounding); the paper's FLOP counter and file format are
# not ours, so GFLOPs and size hold to 1.5 and 0.5 points (measured gaps: 0.73 / 1.24 and 0.31 / 0.48).
PAPER_DELTAS = {"yolov8s-ghostnetv2": (-37.3, -35.3, -36.0), "gnv2": (-41.95, -36.71, -40.44)}
TOLERANCE = {"params": 0.05, "gflops": 1.5, "size_mb": 0.5}
GNV2_STAR_TAPS = (40, 112, 160)  # GhostNetV2's P3 / P4 / P5 widths, where the attention rows sit


@pytest.fixture(scope="module")
def profile():
    cache = {}

    def get(name, nc=2):
        if (name, nc) not in cache:
            cache[name, nc] = profile_model(name, nc=nc, imgsz=640)
        return cache[name, nc]

    return get


def delta(profile, name, key):
    r, base = profile(name), profile("yolov8s")
    return 100.0 * (r[key] - base[key]) / base[key]


@pytest.mark.parametrize("name", sorted(YOLOV10))
def test_yolov10_matches_public_params_and_gflops(profile, name):
    p80, p2, g80 = YOLOV10[name]
    r = profile(name, nc=80)
    assert r["params"] == p80
    assert abs(r["gflops"] / g80 - 1) < 0.005, r["gflops"]
    assert count_params(build_model(name, nc=2)) == p2
    assert build_model(name, nc=2).end2end


@pytest.mark.parametrize("name", sorted(PAPER_DELTAS))
def test_ghostnetv2_and_gnv2_deltas_match_the_paper(profile, name):
    for key, want in zip(("params", "gflops", "size_mb"), PAPER_DELTAS[name]):
        got = delta(profile, name, key)
        assert abs(got - want) <= TOLERANCE[key], f"{name} Δ{key} {got:+.2f}% vs paper {want:+.2f}%"


def test_table3_other_backbones(profile):
    assert abs(delta(profile, "yolov8s-efficientnet", "gflops") - (-39.5)) <= 0.5
    vanilla, base = profile("yolov8s-vanillanet"), profile("yolov8s")
    assert vanilla["params"] < base["params"] and vanilla["gflops"] < base["gflops"]


def test_table4_each_attention_variant_adds_exactly_its_modules_parameters(profile):
    """The attention variants differ from GNV2* by a few thousand parameters (0.03-0.7 points): each must add
    exactly what its paper's module holds at the widths it sits on."""
    from gnv2.models.attention import eca_kernel_size

    p3, p4, p5 = GNV2_STAR_TAPS
    heads, max_dist = 4, 16
    own = {
        "eca": sum(eca_kernel_size(c) for c in (p3, p4, p5)),  # one bias-free 1-D conv per level
        "ese": sum(c * c + c for c in (p3, p4, p5)),  # one full-width 1x1 conv with bias per level
        "cbam": 2 * p5 * (p5 // 16) + 2 * 7 * 7,  # on P5: channel MLP (reduction 16, no bias) + 7x7 spatial conv
        "mhsa": p5 * 3 * p5 + 3 * p5 + 2 * (2 * max_dist + 1) * (p5 // heads),  # qkv 1x1 + rel. positions h, w
    }
    base = profile("yolov8s-ghostnetv2")["params"]
    assert {k: profile(f"yolov8s-ghostnetv2-{k}")["params"] - base for k in own} == own


def test_table4_attention_order(profile):
    names = {k: f"yolov8s-ghostnetv2-{k}" for k in ("ese", "mhsa", "eca", "cbam")}
    rows = {k: profile(n) for k, n in names.items()}
    others = [k for k in rows if k != "cbam"]
    assert all(rows["cbam"]["gflops"] < rows[k]["gflops"] for k in others), {k: r["gflops"] for k, r in rows.items()}
    assert all(rows["eca"]["size_mb"] < rows[k]["size_mb"] for k in rows if k != "eca")
    assert sorted(rows, key=lambda k: rows[k]["params"]) == ["eca", "cbam", "ese", "mhsa"]


def test_table5_downsampling_order(profile):
    cbam = profile("yolov8s-ghostnetv2-cbam")
    adown, rfca = profile("yolov8s-ghostnetv2-cbam-adown"), profile("yolov8s-ghostnetv2-cbam-rfcaconv")
    assert adown["params"] < cbam["params"] and adown["gflops"] < cbam["gflops"]
    assert rfca["params"] > cbam["params"] and rfca["gflops"] > cbam["gflops"]


def test_cli_profile_all_prints_the_four_tables(capsys, monkeypatch):
    """`gnv2 profile --all` layout: the four tables in the paper's row order, every model present, Δ columns.

    The figures are checked above; here profile_model is replaced by a stub so the test stays quick."""
    from gnv2.cli import profile as cli

    def stub(name, nc=2, imgsz=640):
        size = 1.0 + len(name) / 10
        return {"model": name, "nc": nc, "imgsz": imgsz, "params": int(size * 1e6), "gflops": size, "size_mb": size,
                "layers": 1}

    monkeypatch.setattr("gnv2.models.profile.profile_model", stub)
    assert cli.run(argparse.Namespace(model=None, all=True, nc=2, imgsz=640, json=False, no_latency=True,
                                     latency_rounds=20, int8=False)) == 0
    out = capsys.readouterr().out
    assert "not in this zoo" not in out
    sections = out.split("### ")[1:]
    tables = load_grid(PAPER_GRID).tables
    assert len(sections) >= len(tables)
    for table, section in zip(tables, sections):
        assert section.startswith(f"{table.name}: {table.title}")
        lines = [line.split("|")[1:-1] for line in section.splitlines() if line.startswith("| ")]
        assert [c.strip() for c in lines[0]] == ["model", "params (M)", "Δ%", "GFLOPs", "Δ%", "size (MB)", "Δ%"]
        assert [cells[0].strip() for cells in lines[1:]] == [r.model for r in table.rows]
        base = stub("yolov8s")
        for cells in lines[1:]:
            p = stub(cells[0].strip())
            want = "—" if p["model"] == "yolov8s" else f"{100 * (p['params'] - base['params']) / base['params']:+.2f}"
            assert cells[2].strip() == want  # Δ% against yolov8s in every table
