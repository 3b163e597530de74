"""amp on the CPU: BF16 autocast exactly where the CPU's flags say it computes BF16 natively, FP32 otherwise
and with amp off; under BF16 only the forward is lower precision (BN statistics, loss, assigner, EMA FP32)."""

import pytest
import torch
import yaml

import gnv2.utils.cpu as cpu
from gnv2.train import amp, train
from gnv2.train import loss as loss_module
from gnv2.train import trainer as trainer_module

from tiny_recipe import TINY

SAPPHIRE_RAPIDS = {"avx512f", "avx512_bf16", "amx_bf16", "amx_tile"}
COOPER_LAKE = {"avx512f", "avx512_bf16"}
SKYLAKE = {"avx2", "avx512f", "avx512bw"}
ZEN3 = {"avx2", "fma"}


@pytest.mark.parametrize("flags, expected", [(SAPPHIRE_RAPIDS, "bf16"), (COOPER_LAKE, "bf16"), ({"amx_bf16"}, "bf16"),
                                             (SKYLAKE, "fp32"), (ZEN3, "fp32"), (set(), "fp32")])
def test_cpu_precision_is_bf16_exactly_when_the_flags_name_native_bf16(flags, expected):
    assert amp.train_precision(True, "cpu", flags) == expected
    assert amp.train_precision(False, "cpu", flags) == "fp32"  # --amp false forces FP32


def test_cuda_keeps_its_fp16_autocast_and_other_devices_fp32():
    assert amp.train_precision(True, "cuda", set()) == "fp16"
    assert amp.train_precision(False, "cuda", SAPPHIRE_RAPIDS) == "fp32"
    assert amp.train_precision(True, "mps", SAPPHIRE_RAPIDS) == "fp32"


def test_the_bf16_autocast_lowers_a_conv_and_float_predictions_restores_fp32():
    conv = torch.nn.Conv2d(3, 4, 3)
    x = torch.rand(1, 3, 8, 8)
    with amp.autocast("bf16", "cpu"):
        y = conv(x)
    with amp.autocast("fp32", "cpu"):
        z = conv(x)
    assert y.dtype == torch.bfloat16 and z.dtype == torch.float32
    back = amp.float_predictions({"one2many": [y, y], "one2one": (y,)})
    assert [t.dtype for t in back["one2many"] + list(back["one2one"])] == [torch.float32] * 3
    assert conv.weight.dtype == torch.float32


def _record_dtypes(model, kind):
    seen = []
    for m in model.modules():
        if isinstance(m, kind):
            m.register_forward_hook(lambda mod, inp, out: seen.append((inp[0].dtype, out.dtype)))
    return seen


def test_under_bf16_the_convs_compute_in_bf16_and_every_batchnorm_in_fp32():
    from gnv2.models import build_model

    torch.manual_seed(0)
    model = build_model("yolov8n", nc=2).train()
    x = torch.rand(2, 3, 64, 64)
    assert amp.norm_in_fp32(model, "fp32") == [] and amp.norm_in_fp32(model, "fp16") == []
    handles = amp.norm_in_fp32(model, "bf16")
    bn_seen = _record_dtypes(model, torch.nn.BatchNorm2d)
    conv_seen = _record_dtypes(model, torch.nn.Conv2d)
    with amp.autocast("bf16", "cpu"):
        maps = model(x)
    n_bn = sum(isinstance(m, torch.nn.BatchNorm2d) for m in model.modules())
    assert len(handles) == n_bn and len(bn_seen) == n_bn
    assert set(bn_seen) == {(torch.float32, torch.float32)}  # normalisation (and what follows it) in FP32
    assert {out for _, out in conv_seen} == {torch.bfloat16}  # every conv still computes in BF16
    assert torch.float32 in {inp for inp, _ in conv_seen}  # ... on FP32 maps, that autocast casts for it
    sum(m.float().sum() for m in maps).backward()  # gradients flow back through the casts
    trained = [p for p in model.parameters() if p.requires_grad]
    assert trained and all(p.grad is not None and p.grad.dtype == torch.float32 for p in trained)


def test_bf16_norm_bf16_leaves_batchnorm_to_autocast_and_a_typo_is_refused():
    from gnv2.models import build_model
    from gnv2.utils.errors import ConfigError

    model = build_model("yolov8n", nc=2).train()
    assert amp.norm_in_fp32(model, "bf16", "bf16") == []
    bn_seen = _record_dtypes(model, torch.nn.BatchNorm2d)
    with amp.autocast("bf16", "cpu"):
        model(torch.rand(1, 3, 64, 64))
    assert {inp for inp, _ in bn_seen} == {torch.bfloat16}
    with pytest.raises(ConfigError, match="bf16_norm: 'fp16' is not supported"):
        amp.norm_in_fp32(model, "bf16", "fp16")


def test_strided_grouped_convs_compute_in_fp32_under_bf16_equal_to_fp32_with_the_same_state_dict():
    """GNV2's strided depthwise convs: under BF16 autocast their outputs and gradients are exactly an FP32
    conv's; its stride-1 ones stay plain convs (BF16 under autocast)."""
    import copy

    from gnv2.models import build_model

    torch.manual_seed(0)
    model = build_model("gnv2", nc=2).train()
    plain = copy.deepcopy(model)
    keys = {k: v.clone() for k, v in model.state_dict().items()}
    assert amp.grouped_convs_in_fp32(model, "fp32") == 0
    n = amp.grouped_convs_in_fp32(model, "bf16")
    grouped = [m for m in model.modules() if isinstance(m, amp.GroupedConvFP32)]
    assert n == len(grouped) > 5 and all(m.groups > 1 and m.stride != (1, 1) for m in grouped)
    assert not any(type(m) is torch.nn.Conv2d and m.groups > 1 and m.stride != (1, 1) for m in model.modules())
    assert any(type(m) is torch.nn.Conv2d and m.groups > 1 for m in model.modules())  # stride 1: left to autocast
    state = model.state_dict()
    assert list(state) == list(keys) and all(torch.equal(state[k], keys[k]) for k in keys)
    image = torch.rand(1, 3, 64, 64)
    with torch.no_grad():  # outside autocast (validation, export): the plain conv, bit for bit
        assert torch.equal(model.eval()(image), plain.eval()(image))
    model.train(), plain.train()
    conv_seen = _record_dtypes(model, torch.nn.Conv2d)
    with amp.autocast("bf16", "cpu"):
        model(torch.rand(1, 3, 64, 64))
    assert {out for _, out in conv_seen} == {torch.bfloat16, torch.float32}  # dense BF16, strided grouped FP32
    name, conv = next((k, m) for k, m in model.named_modules() if isinstance(m, amp.GroupedConvFP32))
    ref = plain.get_submodule(name)
    x = torch.randn(2, conv.in_channels, 12, 12)
    xa, xb = x.clone().requires_grad_(), x.clone().requires_grad_()
    with amp.autocast("bf16", "cpu"):
        ya = conv(xa)
    yb = ref(xb)
    assert ya.dtype == torch.float32 and torch.equal(ya, yb)
    g = torch.randn_like(yb)
    ya.backward(g)
    yb.backward(g)
    assert torch.equal(xa.grad, xb.grad) and torch.equal(conv.weight.grad, ref.weight.grad)


def test_the_norm_hooks_leave_an_fp32_forward_bit_identical():
    """The EMA's copy carries the hooks too: its FP32 forward (validation, export) must not change."""
    from gnv2.models import build_model

    torch.manual_seed(0)
    model = build_model("yolov8n", nc=2).eval()
    x = torch.rand(1, 3, 64, 64)
    with torch.no_grad():
        before = model(x)
        amp.norm_in_fp32(model, "bf16")
        after = model(x)
    assert torch.equal(before, after)


def _fake_flags(monkeypatch, flags):
    monkeypatch.setattr(cpu, "cpu_flags", lambda: frozenset(flags))


@pytest.mark.parametrize("flags, amp_on, expected", [(SAPPHIRE_RAPIDS, False, "fp32"), (SKYLAKE, True, "fp32")])
def test_train_records_fp32_without_native_bf16_or_with_amp_off(tiny_data, tmp_path, monkeypatch, capsys,
                                                                 flags, amp_on, expected):
    _fake_flags(monkeypatch, flags)
    seen = []
    monkeypatch.setattr(trainer_module, "float_predictions", lambda p: seen.append(p[0].dtype) or p)
    run = train("yolov8n", str(tiny_data), out=str(tmp_path), name="r", amp=amp_on, val=False,
                **dict(TINY, batch=16, nbs=16))
    assert yaml.safe_load((run / "args.yaml").read_text())["precision"] == expected
    assert set(seen) == {torch.float32}
    printed = capsys.readouterr()
    assert ("precision: fp32 (amp off)" if not amp_on else "precision: fp32 (no native BF16") in printed.out + printed.err


def test_forced_bf16_runs_the_forward_in_bf16_and_keeps_bn_loss_assigner_and_ema_fp32(tiny_data, tmp_path,
                                                                                        monkeypatch, capsys):
    """The BF16 path on any CPU (its flags mocked): autocast emulates BF16 where the hardware lacks it."""
    _fake_flags(monkeypatch, SAPPHIRE_RAPIDS)
    raw, assigner_inputs, losses, layouts, norm_inputs, kept = [], [], [], [], [], {}

    def recording_float_predictions(preds):
        raw.extend(p.dtype for p in preds)
        return amp.float_predictions(preds)

    def recording_assign(*args, **kw):
        assigner_inputs.extend(a.dtype for a in args if isinstance(a, torch.Tensor) and a.is_floating_point())
        return real_assign(*args, **kw)

    real_assign, real_build_loss = loss_module.task_aligned_assign, trainer_module.build_loss

    def recording_build_loss(model, cfg):
        fn = real_build_loss(model, cfg)
        model.register_forward_pre_hook(  # channels_last: true feeds a channels-last batch on the CPU too
            lambda m, inp: layouts.append(inp[0].is_contiguous(memory_format=torch.channels_last)) if m.training else None)
        fn.register_forward_hook(lambda m, inp, out: losses.append((out[0].dtype, out[1].dtype)))
        for m in model.modules():  # what each BatchNorm computes on while training
            if isinstance(m, torch.nn.BatchNorm2d):
                m.register_forward_hook(lambda mod, inp, out: norm_inputs.append(inp[0].dtype) if mod.training else None)
        return fn

    real_after_train = trainer_module.Trainer.after_train

    def keep_trainer(self):
        kept["trainer"] = self
        return real_after_train(self)

    grouped_calls, real_grouped = [], amp.grouped_convs_in_fp32
    monkeypatch.setattr(amp, "grouped_convs_in_fp32", lambda m, p: grouped_calls.append(p) or real_grouped(m, p))
    monkeypatch.setattr(trainer_module, "float_predictions", recording_float_predictions)
    monkeypatch.setattr(loss_module, "task_aligned_assign", recording_assign)
    monkeypatch.setattr(trainer_module, "build_loss", recording_build_loss)
    monkeypatch.setattr(trainer_module.Trainer, "after_train", keep_trainer)
    run = train("yolov8n", str(tiny_data), out=str(tmp_path), name="bf16", bf16_norm="fp32", **TINY)

    assert yaml.safe_load((run / "args.yaml").read_text())["precision"] == "bf16"
    printed = capsys.readouterr()
    assert ("precision: bf16 (dense, stride-1 grouped and 3x3 stride-2 depthwise convs bf16; other strided grouped "
            "convs fp32; BatchNorm fp32)"
            in printed.out + printed.err)
    assert grouped_calls == ["bf16"]  # the trainer prepared the model for its precision
    steps = 32 // TINY["batch"]
    assert raw and set(raw) == {torch.bfloat16} and len(raw) == 3 * steps  # three maps per training step
    assert assigner_inputs and set(assigner_inputs) == {torch.float32}
    assert layouts == [True] * steps
    assert norm_inputs and set(norm_inputs) == {torch.float32}  # BF16 convs, FP32 normalisation
    assert losses and set(losses) == {(torch.float32, torch.float32)}
    t = kept["trainer"]
    bns = [m for m in t.model.modules() if isinstance(m, torch.nn.BatchNorm2d)]
    assert bns and all(m.running_mean.dtype == m.running_var.dtype == torch.float32 for m in bns)
    assert any(float(m.running_var.sub(1).abs().max()) > 1e-3 for m in bns)  # the statistics did move
    assert all(p.dtype == torch.float32 for p in t.model.parameters())
    ema = [v for v in t.ema.ema.state_dict().values() if v.is_floating_point()]
    assert ema and all(v.dtype == torch.float32 for v in ema) and t.ema.updates == steps
