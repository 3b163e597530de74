"""Knowledge distillation from a frozen teacher (``gnv2 train --teacher T.pt``).

Three terms, each zero for a student identical to its teacher:

- classification: per class the binary KL between the teacher's and the student's sigmoid scores (both at
  ``temperature``), on the classes the two share by name;
- localisation: KL between the teacher's and the student's DFL bin distributions (softmax at ``temperature``,
  times temperature squared, the usual gradient scale);
- feature imitation (``distill_feat`` > 0): MSE between the teacher's neck maps (the head's inputs) and the
  student's through a 1x1 adapter per level, initialised to the identity on the shared channels (exactly the
  identity when the widths match, so an identical student starts at zero loss; with other widths it copies the
  first min(widths) channels and starts above zero).

Both head terms are weighted per anchor by the teacher's best score on the shared classes, so they follow
what the teacher sees as objects instead of spreading over the background anchors.

The teacher is held by the trainer's ``Distiller``, never by the student: it is not in the student's state
dict, EMA, optimizer, SyncBN conversion or checkpoints. Under DDP every rank runs its own copy. The adapters
(feature imitation only) have their own Adam, stepped with the student's optimizer; they are not saved, so a
resumed run starts them again from the identity.
"""

import time
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn
from tqdm import tqdm

from gnv2.train.val_loss import PredictWithMaps
from gnv2.utils.errors import ConfigError

ADAPTER_LR = 1e-3  # the adapters' Adam: scale-invariant, so AMP's loss scale and the DDP world factor do not matter


def class_map(student_names, teacher_names, teacher_source="teacher"):
    """(student index, teacher index) pairs of the classes named alike (case and spaces ignored).

    A teacher with no class in common teaches nothing: one ConfigError naming both class lists."""
    key = [str(n).strip().lower() for n in teacher_names]
    pairs = [(i, key.index(str(n).strip().lower())) for i, n in enumerate(student_names)
             if str(n).strip().lower() in key]
    if not pairs:
        raise ConfigError(f"--teacher {teacher_source}: no class in common with the data (teacher: "
                          f"{_few(teacher_names)}; data: {_few(student_names)}); use a teacher trained on some "
                          f"of these classes")
    return pairs


def _few(names, n=6):
    names = list(names)
    return ", ".join(map(str, names[:n])) + (f", ... ({len(names)} classes)" if len(names) > n else "")


def flat_head(maps, reg_max):
    """Per-level head maps [(B, 4*reg_max + nc, H, W)] -> (B, A, 4, reg_max) box logits, (B, A, nc) class logits."""
    b = maps[0].shape[0]
    flat = torch.cat([m.float().reshape(b, m.shape[1], -1) for m in maps], 2).permute(0, 2, 1)
    box, cls = flat.split((4 * reg_max, flat.shape[-1] - 4 * reg_max), -1)
    return box.reshape(b, box.shape[1], 4, reg_max), cls


def binary_kl_with_logits(student, teacher, temperature):
    """KL(Bernoulli(sigmoid(t/T)) || Bernoulli(sigmoid(s/T))) elementwise: BCE(s, p_t) - BCE(t, p_t) >= 0."""
    target = torch.sigmoid(teacher / temperature)
    return (F.binary_cross_entropy_with_logits(student / temperature, target, reduction="none")
            - F.binary_cross_entropy_with_logits(teacher / temperature, target, reduction="none"))


def head_distill_losses(student_maps, teacher_maps, pairs, reg_max=16, temperature=2.0):
    """(cls, dfl) distillation losses of one head output against the teacher's (same anchors).

    ``pairs`` from ``class_map``. Each anchor counts by the teacher's best sigmoid score on the shared
    classes; both terms are that weighted sum over the sum of the weights (per image mean)."""
    s_box, s_cls = flat_head(student_maps, reg_max)
    with torch.no_grad():
        t_box, t_cls = flat_head(teacher_maps, reg_max)
    if s_box.shape[1] != t_box.shape[1]:
        raise ConfigError(f"--teacher: its head has {t_box.shape[1]} anchors where the student has {s_box.shape[1]} "
                          f"(other strides or levels); use a teacher with the student's head levels (P3-P5)")
    s_idx = torch.tensor([s for s, _ in pairs], device=s_cls.device)
    t_idx = torch.tensor([t for _, t in pairs], device=s_cls.device)
    s_cls, t_cls = s_cls.index_select(-1, s_idx), t_cls.index_select(-1, t_idx)
    weight = torch.sigmoid(t_cls).amax(-1)  # (B, A)
    norm = weight.sum().clamp(min=1e-6)
    t = temperature
    cls = (binary_kl_with_logits(s_cls, t_cls, t).sum(-1) * weight).sum() / norm
    log_p_s = F.log_softmax(s_box / t, -1)
    log_p_t = F.log_softmax(t_box / t, -1)
    kl = (log_p_t.exp() * (log_p_t - log_p_s)).sum(-1).mean(-1)  # (B, A): mean over the 4 sides
    dfl = (kl * weight).sum() / norm * t * t
    return cls, dfl


def identity_adapter(c_student, c_teacher):
    """A 1x1 conv student width -> teacher width: identity on the first min(widths) channels, zero elsewhere."""
    conv = nn.Conv2d(c_student, c_teacher, 1, bias=True)
    with torch.no_grad():
        conv.weight.zero_()
        conv.bias.zero_()
        n = min(c_student, c_teacher)
        conv.weight[torch.arange(n), torch.arange(n), 0, 0] = 1.0
    return conv


def feature_loss(adapters, student_feats, teacher_feats):
    """Mean over levels of the MSE between adapted student neck maps and the teacher's."""
    losses = [F.mse_loss(a(s.float()), t.float()) for a, s, t in zip(adapters, student_feats, teacher_feats)]
    return torch.stack(losses).mean()


def head_inputs(model):
    """A forward pre-hook on ``model``'s head keeping its inputs (the neck maps): (store list, handle)."""
    store = []

    def keep(module, inputs):
        store[:] = list(inputs[0])

    return store, model.head.register_forward_pre_hook(keep)


def one2many(raw):
    """The branch distillation reads: YOLOv10's one-to-many maps, else the maps themselves."""
    return raw["one2many"] if isinstance(raw, dict) else raw


def load_teacher(path, device):
    """The teacher model (frozen, eval mode, on ``device``) from a gnv2 .pt (converted reference weights too)."""
    from gnv2.runtime.loader import load_model

    if not str(path).lower().endswith(".pt") or not Path(path).is_file():
        raise ConfigError(f"--teacher {path}: not a .pt file (a gnv2 .pt, or reference weights converted with "
                          f"`gnv2 convert`)")
    teacher = load_model(path).model.to(device).eval()
    for p in teacher.parameters():
        p.requires_grad_(False)
    return teacher


class Distiller:
    """What ``--teacher`` adds to the training loss: ``loss(images, preds) -> weighted distillation total``.

    Held by the trainer beside the student (never inside it). Keeps the epoch's teacher seconds and mean
    terms for ``end_epoch``."""

    def __init__(self, teacher, student, student_names, hyp, source="teacher", device="cpu"):
        self.teacher, self.source = teacher, str(source)
        self.pairs = class_map(student_names, teacher.names, source)
        self.reg_max, self.temperature = student.head.reg_max, float(hyp["temperature"])
        if teacher.head.reg_max != self.reg_max:
            raise ConfigError(f"--teacher {source}: DFL with {teacher.head.reg_max} bins, the student has "
                              f"{self.reg_max}; use a teacher with the same reg_max")
        self.gains = (hyp["distill_cls"], hyp["distill_dfl"], hyp["distill_feat"])
        self.wrapped = PredictWithMaps(teacher)  # eval-mode layers, the head's raw maps
        self.adapters, self.adapter_opt = None, None
        if self.gains[2] > 0:
            self.student_feats, self.student_hook = head_inputs(student)
            self.teacher_feats, self.teacher_hook = head_inputs(teacher)
            self.adapters = self._build_adapters(student, device)
            self.adapter_opt = torch.optim.Adam(self.adapters.parameters(), lr=ADAPTER_LR)
        self.reset()

    def _build_adapters(self, student, device):
        probe = torch.zeros(1, 3, 64, 64, device=device)
        with torch.no_grad():
            was = student.training
            student.eval()
            student(probe)
            student.train(was)
            self.teacher(probe)
        widths = [(s.shape[1], t.shape[1]) for s, t in zip(self.student_feats, self.teacher_feats)]
        return nn.ModuleList(identity_adapter(cs, ct) for cs, ct in widths).to(device)

    def reset(self):
        self.seconds, self.sums, self.count = 0.0, torch.zeros(3), 0

    def __call__(self, images, preds):
        t0 = time.perf_counter()
        with torch.no_grad():
            _, raw = self.wrapped(images)
        self.seconds += time.perf_counter() - t0
        cls, dfl = head_distill_losses(one2many(preds), one2many(raw), self.pairs, self.reg_max, self.temperature)
        feat = cls.new_zeros(())
        if self.adapters is not None:
            feat = feature_loss(self.adapters, self.student_feats, [t.detach() for t in self.teacher_feats])
        parts = torch.stack((cls * self.gains[0], dfl * self.gains[1], feat * self.gains[2]))
        self.sums += parts.detach().cpu()
        self.count += 1
        return parts.sum() * images.shape[0]  # per image, summed over the batch, as the detection loss

    def step(self, dist_info=None):
        """The adapters' optimizer step (with the student's); their gradients averaged over DDP ranks."""
        if self.adapter_opt is None:
            return
        if dist_info is not None and dist_info.enabled:
            import torch.distributed as dist

            for p in self.adapters.parameters():
                if p.grad is not None:
                    dist.all_reduce(p.grad)
        grads = [p.grad for p in self.adapters.parameters() if p.grad is not None]
        if all(bool(torch.isfinite(g).all()) for g in grads):  # AMP's skipped steps skip here too
            self.adapter_opt.step()
        self.adapter_opt.zero_grad(set_to_none=True)

    def state(self):
        """The feature adapters and their Adam (what a resumed run needs to continue them), or None."""
        if self.adapters is None:
            return None
        return {"adapters": self.adapters.state_dict(), "adapter_opt": self.adapter_opt.state_dict()}

    def load(self, state):
        """Continue from ``state()`` of a killed run (nothing to do without feature imitation)."""
        if self.adapters is None or not state:
            return
        self.adapters.load_state_dict(state["adapters"])
        self.adapter_opt.load_state_dict(state["adapter_opt"])

    def end_epoch(self, epoch, run_dir=None):
        """Print (and append to RUN/distill.csv) the epoch's teacher seconds and mean distillation terms."""
        mean = (self.sums / max(self.count, 1)).tolist()
        tqdm.write(f"teacher {self.source}: {self.seconds:.1f} s this epoch (forward passes); distill cls "
                   f"{mean[0]:.4f} dfl {mean[1]:.4f} feat {mean[2]:.4f}")
        if run_dir is not None:
            path = Path(run_dir) / "distill.csv"
            head = "" if path.is_file() else "epoch,teacher_s,distill_cls,distill_dfl,distill_feat\n"
            with open(path, "a") as f:
                f.write(head + f"{epoch + 1},{self.seconds:.3f},{mean[0]:.6f},{mean[1]:.6f},{mean[2]:.6f}\n")
        self.reset()


def build_distiller(hyp, student, student_names, device, teacher_path=None):
    """A Distiller when the settings name a teacher (``teacher``), else None."""
    path = teacher_path or hyp["teacher"]
    if not path:
        return None
    return Distiller(load_teacher(path, device), student, student_names, hyp, source=path, device=device)
