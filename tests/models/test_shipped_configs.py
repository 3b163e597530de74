"""Shipped YAMLs by name from any folder, and ``model=yolov8n.yaml`` as the reference reads it (issue 21).

Every test runs from an empty temp folder, so the checkout's ``configs`` link is not found as a relative path
and only the package's own files (gnv2/configs) can answer."""

import pytest

from gnv2.ablate.grid import PAPER_GRID, load_grid
from gnv2.models.zoo import build_model, resolve
from gnv2.utils.errors import ConfigError, UserError
from gnv2.utils.shipped import CONFIGS_DIR, shipped_config
from hostile.harness import assert_one_error, run_gnv2
from models.test_models_foundation import MINIMAL  # a 2-class model of five convs

ONE_TABLE_GRID = "name: mine\nbaseline: yolov8n\nrows: [yolov8n]\n"


def n_params(model):
    return sum(p.numel() for p in model.parameters())


@pytest.fixture()
def elsewhere(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert not (tmp_path / "configs").exists()
    return tmp_path


def test_zoo_name_dot_yaml_builds_that_zoo_model_from_scratch(elsewhere):
    path, scale, name = resolve("yolov8n.yaml")
    assert (path, scale, name) == (CONFIGS_DIR / "models" / "yolov8.yaml", "n", "yolov8n")
    model, zoo = build_model("yolov8n.yaml"), build_model("yolov8n")
    assert model.yaml["scale"] == "n" and model.model_name == "yolov8n"
    assert n_params(model) == n_params(zoo) == 3157200
    assert resolve("gnv2.yaml") == resolve("gnv2")  # an alias + .yaml too


def test_shipped_model_yaml_by_file_name_or_configs_path(elsewhere):
    ghost = resolve("yolov8s-ghostnetv2.yaml")
    assert ghost[0] == CONFIGS_DIR / "models" / "yolov8s-ghostnetv2.yaml"
    assert resolve("configs/models/yolov8.yaml")[0] == CONFIGS_DIR / "models" / "yolov8.yaml"
    model = build_model("configs/models/yolov8.yaml", nc=2)
    assert model.nc == 2 and model.model_name == "yolov8" and n_params(model) > 1_000_000


def test_an_existing_path_wins_over_shipped_and_zoo(elsewhere):
    (elsewhere / "yolov8n.yaml").write_text(MINIMAL)
    (elsewhere / "configs" / "models").mkdir(parents=True)
    (elsewhere / "configs" / "models" / "yolov8.yaml").write_text(MINIMAL)
    for name in ("yolov8n.yaml", "configs/models/yolov8.yaml"):
        model = build_model(name)
        assert model.nc == 2 and n_params(model) < 1_000_000, name


def test_unknown_model_yaml_names_itself(elsewhere):
    with pytest.raises(UserError, match=r"model YAML not found: nosuch\.yaml"):
        build_model("nosuch.yaml")
    with pytest.raises(UserError, match="model YAML not found"):
        build_model("sub/yolov8n.yaml")  # a path with folders is a path: no zoo fallback


def test_shipped_grid_by_name_from_any_folder(elsewhere):
    paper = load_grid(PAPER_GRID)
    for name in ("paper", "paper.yaml", "configs/ablation/paper.yaml"):
        grid = load_grid(name)
        assert grid.source == str(PAPER_GRID), name
        assert [t.name for t in grid.tables] == [t.name for t in paper.tables]
    assert shipped_config("table3", "ablation") == CONFIGS_DIR / "ablation" / "table3.yaml"


def test_an_existing_grid_path_wins_and_a_missing_one_lists_the_shipped(elsewhere):
    (elsewhere / "paper.yaml").write_text(ONE_TABLE_GRID)
    assert [t.name for t in load_grid("paper.yaml").tables] == ["mine"]
    with pytest.raises(ConfigError, match=r"nosuch: grid file not found \(.*demo, paper, table3"):
        load_grid("nosuch")


def test_cli_grid_by_name_outside_a_checkout(elsewhere):
    listed = run_gnv2("ablate", "--grid", "demo", "--list", cwd=elsewhere)
    assert listed.rc == 0, listed.err
    assert listed.out.strip() and all(len(line.split("\t")) == 4 for line in listed.out.splitlines())
    assert_one_error(run_gnv2("ablate", "--grid", "nosuch", "--list", cwd=elsewhere), "ablate",
                     "nosuch", "grid file not found")
