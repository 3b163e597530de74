"""`gnv2 train` / `gnv2 val` argument handling: every hyper-parameter is a flag; user mistakes are one line."""

import pytest

from gnv2.cli import build_parser, main
from gnv2.utils.defaults import load_defaults


def test_every_default_key_is_a_train_flag():
    parser = build_parser()
    args = parser.parse_args(["train", "--data", "d.yaml", "--close-mosaic", "5", "--lr0", "1e-3", "--cos-lr",
                              "--optimizer", "AdamW", "--device", "cpu", "--no-amp"])
    assert args.close_mosaic == 5 and args.lr0 == 0.001 and args.cos_lr is True and args.amp is False
    assert args.optimizer == "AdamW" and args.device == "cpu"
    untouched = parser.parse_args(["train", "--data", "d.yaml"])
    assert all(getattr(untouched, key) is None for key in load_defaults())  # defaults come from the YAML
    assert untouched.resume is None and parser.parse_args(["train", "--resume"]).resume is True


def test_user_mistakes_are_one_line_errors(tmp_path, capsys, tiny_data):
    bad = tmp_path / "train.yaml"
    bad.write_text("epochs: 3\nlr: 0.1\n")
    assert main(["train", "--data", str(tiny_data), "--config", str(bad), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "train.yaml:2: unknown hyper-parameter 'lr'" in err
    assert main(["train"]) == 2
    assert "--data is required" in capsys.readouterr().err
    assert main(["val", "--weights", str(tmp_path / "missing.pt"), "--data", str(tiny_data)]) == 2
    assert "missing.pt" in capsys.readouterr().err
    assert main(["train", "--resume", str(tmp_path / "nowhere")]) == 2
    assert "nowhere" in capsys.readouterr().err


def test_val_rejects_weights_of_other_classes(tmp_path, capsys, tiny_data):
    from gnv2.models import build_model
    from gnv2.models.io import save_weights

    weights = save_weights(build_model("yolov8n", nc=3, names=["a", "b", "c"]), tmp_path / "three.pt")
    assert main(["val", "--weights", str(weights), "--data", str(tiny_data)]) == 2
    assert "differ" in capsys.readouterr().err


@pytest.mark.parametrize("flag", ["--help"])
def test_help_lists_recipe_flags(flag, capsys):
    with pytest.raises(SystemExit):
        main(["train", flag])
    text = capsys.readouterr().out
    for f in ("--warmup-bias-lr", "--close-mosaic", "--save-period-iters", "--sync-bn", "--resume"):
        assert f in text


def test_project_is_the_references_name_for_out_in_flags_keywords_and_yaml(tmp_path):
    from gnv2.train.config import given_keys, resolve_config
    from gnv2.utils.errors import ConfigError

    assert build_parser().parse_args(["train", "--data", "d.yaml", "--project", "p"]).out == "p"
    assert resolve_config(project="p")["out"] == "p" and "project" not in resolve_config(project="p")
    cfg = tmp_path / "c.yaml"
    cfg.write_text("epochs: 2\nproject: q\n")
    assert resolve_config(cfg)["out"] == "q" and resolve_config(cfg, out="r")["out"] == "r"  # the flag wins
    assert given_keys(cfg) == {"epochs", "out"}
    with pytest.raises(ConfigError, match="'project' is another name for 'out'; give one of them"):
        resolve_config(project="p", out="o")
    cfg.write_text("out: a\nproject: b\n")
    with pytest.raises(ConfigError, match=r"c.yaml:2: 'project' is another name for 'out'"):
        resolve_config(cfg)


def test_val_half_on_a_cpu_is_refused_as_predict_refuses_it(tmp_path, capsys, tiny_data):
    import torch

    from gnv2.models import build_model
    from gnv2.models.io import save_weights

    if torch.cuda.is_available():
        pytest.skip("the CPU refusal of --half is for machines without CUDA")
    weights = save_weights(build_model("yolov8n", nc=2, names=["person", "cow"]), tmp_path / "two.pt")
    # before, --half was dropped without a word on a CPU and FP32 metrics were printed for it
    assert main(["val", "--weights", str(weights), "--data", str(tiny_data), "--half", "--out", str(tmp_path / "v")]) == 3
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "needs a CUDA device" in err and not (tmp_path / "v").exists()
