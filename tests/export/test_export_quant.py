"""FP16 and INT8 exports of the learning test's model keep its accuracy, measured by `gnv2 val`."""

import json

import pytest

from export_helpers import one_torch_thread_per_module, run_cli  # noqa: F401 (autouse fixture)


def val_map50(weights, data, capsys):
    code, out, err = run_cli(["val", "--weights", weights, "--data", data, "--json", "--workers", 0, "--no-plots",
                              "--out", f"{weights}.val"], capsys)  # its run folder beside the file, not in the cwd
    assert code == 0, err
    return json.loads(out.strip().splitlines()[-1])["mAP50"]


@pytest.fixture(scope="module")
def pt_map50(trained_synth):
    """The .pt's mAP50 through the same validate_weights that `gnv2 val` calls (capsys is per test)."""
    from gnv2.eval.validate import validate_weights

    metrics = validate_weights(trained_synth.weights, trained_synth.data, workers=0, progress=False)
    assert metrics.map50 > 0.5, "the learning test's model should have learned the synthetic objects"
    return metrics.map50


@pytest.mark.parametrize("fmt, max_drop", [("onnx", 0.001), ("onnx-fp16", 0.01), ("onnx-int8", 0.02)])
def test_exported_map50_within_budget(trained_synth, pt_map50, fmt, max_drop, tmp_path, capsys):
    out = tmp_path / f"m-{fmt}.onnx"
    code, stdout, err = run_cli(["export", "--weights", trained_synth.weights, "--format", fmt, "--data",
                                 trained_synth.data, "--calib", 64, "--out", out], capsys)
    assert code == 0, err
    print(stdout.strip())
    got = val_map50(out, trained_synth.data, capsys)
    print(f"{fmt}: mAP50 {got:.4f} vs PyTorch {pt_map50:.4f} ({100 * (got - pt_map50):+.2f} points)")
    assert got >= pt_map50 - max_drop
    assert abs(got - pt_map50) <= max(max_drop, 0.01)  # a large gain would mean a different model, not luck
