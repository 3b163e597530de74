"""Grid files: the paper's configs, shared train settings refined per table, and errors that name the row."""

from pathlib import Path

import pytest

from gnv2.ablate.grid import load_grid
from gnv2.ablate.plan import expand
from gnv2.utils.errors import ConfigError

ABLATION = Path(__file__).resolve().parents[2] / "gnv2" / "configs" / "ablation"
BASELINES = {"table3": "yolov8s", "table4": "yolov8s-ghostnetv2", "table5": "yolov8s-ghostnetv2-cbam",
             "table6": "yolov8s"}
# The paper's Tables 3-6 (title, rows in the paper's order) as zoo names: what the grid files must say.
PAPER = {
    "table3": ("Backbones", ["yolov8s", "yolov8s-vanillanet", "yolov8s-efficientnet", "yolov8s-ghostnetv2"]),
    "table4": ("Attention on GNV2*", ["yolov8s-ghostnetv2", "yolov8s-ghostnetv2-ese", "yolov8s-ghostnetv2-mhsa",
                                      "yolov8s-ghostnetv2-eca", "yolov8s-ghostnetv2-cbam"]),
    "table5": ("Downsampling on GNV2*-CBAM", ["yolov8s-ghostnetv2-cbam", "yolov8s-ghostnetv2-cbam-adown",
                                              "yolov8s-ghostnetv2-cbam-rfcaconv", "gnv2"]),
    "table6": ("YOLO series", ["yolov5n", "yolov5s", "yolov8n", "yolov8s", "yolov10n", "yolov10s", "gnv2"]),
}


@pytest.mark.parametrize("name", sorted(BASELINES))
def test_table_files_are_the_paper_tables(name):
    grid = load_grid(ABLATION / f"{name}.yaml")
    (table,) = grid.tables
    assert table.name == name
    assert [r.model for r in table.rows] == PAPER[name][1]
    assert table.baseline == BASELINES[name]
    assert table.title == PAPER[name][0]


def test_paper_grid_has_four_tables_and_16_distinct_runs():
    grid = load_grid(ABLATION / "paper.yaml")
    assert [t.name for t in grid.tables] == ["table3", "table4", "table5", "table6"]
    runs, layout = expand(grid)
    distinct = {m for _, models in PAPER.values() for m in models}
    assert len(distinct) == 16
    assert sorted(r.model for r in runs) == sorted(distinct)
    # a recurring baseline is one run shared by the rows of both tables
    yolov8s = next(r for r in runs if r.model == "yolov8s")
    assert yolov8s.members == [("table3", "yolov8s"), ("table6", "yolov8s")]
    table6_ids = [ids for t, rows in layout if t.name == "table6" for _, ids in rows]
    assert ["table3-yolov8s-s0"] in table6_ids


def test_shared_train_is_refined_by_table_then_row_then_cli(tmp_path):
    (tmp_path / "one.yaml").write_text("name: one\ntrain: {imgsz: 64}\nrows: [yolov8n]\n")
    grid_file = tmp_path / "g.yaml"
    grid_file.write_text(
        "train: {epochs: 5, imgsz: 96, batch: 4}\n"
        "tables:\n"
        "  - name: a\n    train: {imgsz: 128}\n"
        "    rows:\n      - yolov8n\n      - {model: yolov5n, label: v5-fast, overrides: {lr0: 0.02, epochs: 7}}\n"
        "  - one.yaml\n")
    grid = load_grid(grid_file)
    runs, _ = expand(grid)
    by_id = {r.run_id: r.settings for r in runs}
    assert by_id["a-yolov8n-s0"] == {"epochs": 5, "imgsz": 128, "batch": 4, "seed": 0}
    assert by_id["a-v5-fast-s0"] == {"epochs": 7, "imgsz": 128, "batch": 4, "lr0": 0.02, "seed": 0}
    assert by_id["one-yolov8n-s0"] == {"epochs": 5, "imgsz": 64, "batch": 4, "seed": 0}
    runs, _ = expand(grid, cli_overrides={"epochs": 2, "imgsz": None})
    assert {r.settings["epochs"] for r in runs} == {2}
    assert {r.settings["imgsz"] for r in runs} == {128, 64}


def test_row_ids_are_stable_filesystem_safe_and_carry_table_and_seed(tmp_path):
    g = tmp_path / "g.yaml"
    g.write_text("name: t-1\nrows:\n  - {model: yolov8n, label: 'v8 n/with space'}\n  - yolov5n\n")
    ids = [r.run_id for r in expand(load_grid(g), seeds=3)[0]]
    assert ids == [f"t-1-v8_n_with_space-s{s}" for s in range(3)] + [f"t-1-yolov5n-s{s}" for s in range(3)]
    assert ids == [r.run_id for r in expand(load_grid(g), seeds=3)[0]]
    assert all("/" not in i and " " not in i for i in ids)
    seeds = [r.seed for r in expand(load_grid(g), seeds=2, cli_overrides={})[0]]
    assert seeds == [0, 1, 0, 1]


BAD = [
    ("rows: []\n", "'rows' must be a non-empty list"),
    ("rows:\n  - yolov8n\n  - {label: x}\n", "row 2, line 3: 'model' must be"),
    ("rows:\n  - yolov8n\n  - {model: yolov5n, modle: 1}\n", "row 2, line 3: unknown key 'modle'"),
    ("rows:\n  - yolov8n\n  - {model: yolov5n, overrides: {lr: 0.1}}\n", "row 2, line 3: overrides: unknown train setting 'lr'"),
    ("rows:\n  - yolov8n\n  - {model: yolov5n, overrides: {data: x.yaml}}\n", "set by the grid runner"),
    ("rows:\n  - yolov8n\n  - {model: yolov8n}\n", "row 2, line 3: label 'yolov8n' is already used by row 1"),
    ("baseline: yolov8s\nrows: [yolov8n, yolov5n]\n", "baseline 'yolov8s' is not one of the rows"),
    ("train: {epochs: many}\nrows: [yolov8n]\n", "--epochs many: expected a whole number"),
    ("train: {imgsz: 100}\nrows: [yolov8n]\n", "imgsz must be a multiple of 32"),
    ("rows: [yolov8n]\ntables: []\n", "not both"),
    ("name: bad/name\nrows: [yolov8n]\n", "table 'name' must be"),
    ("rows:\n  - yolov8n\n  - {model: yolov5n, label: [x]}\n", "'label' must be a non-empty string"),
    ("rows: [yolov8n\n", "not valid YAML"),
]


@pytest.mark.parametrize("text, message", BAD)
def test_mistakes_name_the_file_and_row(tmp_path, text, message):
    g = tmp_path / "mistake.yaml"
    g.write_text(text)
    with pytest.raises(ConfigError) as e:
        expand(load_grid(g))
    assert message in str(e.value)
    assert "mistake.yaml" in str(e.value)


def test_duplicate_table_names_and_clashing_row_ids(tmp_path):
    g = tmp_path / "dup.yaml"
    g.write_text("tables:\n  - {name: a, rows: [yolov8n]}\n  - {name: a, rows: [yolov5n]}\n")
    with pytest.raises(ConfigError, match="table name 'a' is used twice"):
        load_grid(g)
    g.write_text("rows:\n  - {model: yolov8n, label: 'x y'}\n  - {model: yolov5n, label: 'x/y'}\n")
    with pytest.raises(ConfigError, match="row 2.*row id 'dup-x_y-s0'"):
        expand(load_grid(g))


def test_model_yaml_paths_resolve_against_the_grid_file(tmp_path):
    (tmp_path / "models").mkdir()
    (tmp_path / "models" / "mine.yaml").write_text("nc: 2\n")
    g = tmp_path / "g.yaml"
    g.write_text("rows: [models/mine.yaml, yolov8n]\n")
    (table,) = load_grid(g).tables
    assert table.rows[0].model == str((tmp_path / "models" / "mine.yaml").resolve())
    assert table.rows[0].label == "models/mine.yaml"
    assert table.rows[1].model == "yolov8n"
