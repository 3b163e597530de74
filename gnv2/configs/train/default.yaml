# gnv2 training defaults: the YOLOv8 recipe. Every key is a `gnv2 train --key value` flag
# (underscores may be written as dashes) and a keyword of gnv2.train.train(...).

# --- run ---
epochs: 100            # total epochs
imgsz: 640             # square train/val size (multiple of 32)
batch: 16              # total batch size (split over DDP ranks)
workers: 8             # dataloader workers per rank (clamped to the CPU count)
device: null           # null = cuda:0 when available else cpu; "cpu", "cuda:0", ...
seed: 0                # same seed on CPU -> same losses
deterministic: true    # deterministic algorithms where torch offers them
weights: null          # start from these weights (a gnv2 .pt or a YOLOv8-reference checkpoint): every tensor whose
                       # name (layer by layer, backbone and head each from their first row) and shape match is copied
fraction: 1.0          # train on the first share of the training images (in the set's order; validation keeps all)
freeze: null           # rows that keep their starting weights: N = the first N rows (10: YOLOv8's backbone; 1: a
                       # GhostNetV2 / timm backbone row), or a list [0, 1, 2]; their BatchNorm statistics still update
out: runs/train        # run folders are written under this folder
name: exp              # run folder name; exp, exp2, exp3, ... when it exists
exist_ok: false        # reuse out/name instead of incrementing
save_period_iters: 500 # also write weights/last.pt every N optimizer steps inside an epoch (0 = only at epoch end) so a killed run resumes mid-epoch
val: true              # validate (EMA weights) after each epoch
patience: 100          # stop when validation fitness has not improved for this many epochs (0 = off)
plots: true            # results.png, PR/confusion PNGs, prediction grid
cache_dir: null        # optional dataloader cache folder
sync_bn: false         # convert BatchNorm to SyncBatchNorm under DDP
amp: true              # mixed precision: FP16 on CUDA, BF16 on a CPU with native BF16 (amx_bf16/avx512_bf16)
bf16_norm: bf16        # under BF16 autocast: BatchNorm in bf16 (the fastest step) or fp32 (with the activation after it;
                       # yolov8n learned closer to FP32 on synth240, GNV2 worse on the demo's budget); strided dw fp32
channels_last: true    # channels_last activations (CPU and CUDA; the model's weights too on CUDA)
cache: auto            # decoded training/val images in RAM: auto = when they take <= 1/4 of available memory; ram; none
conv_kernel: direct    # CPU training convs: direct (oneDNN; the same bits every run); row-depthwise (1xk depthwise weight
                       # gradient through the transposed problem); winograd (that, plus 3x3 stride-1 convs through
                       # NNPACK); the fast two only when named here: never chosen by timing, a resumed run keeps its own

# --- optimisation ---
optimizer: auto        # SGD (momentum, Nesterov), AdamW, or auto: by the run's length (nominal steps =
                       # ceil(images / max(batch, nbs)) x epochs): SGD for long runs; for short ones AdamW at
                       # lr0 0.002*5/(4+nc), momentum 0.9, warmup_bias_lr 0, nbs = batch, close_mosaic at most
                       # epochs // 2, o2o_anneal 0.25, o2o_cls_lr 5, o2o_detach false, and from scratch
                       # backbone_lr 5 (keys you set are kept)
short_run_steps: 10000 # optimizer auto: fewer nominal steps than this is a short run
lr0: 0.01              # initial learning rate
backbone_lr: 1.0       # lr multiplier of a GhostNetV2 / EfficientNet / VanillaNet / timm backbone row (short runs from scratch: 5)
lrf: 0.01              # final learning rate = lr0 * lrf
cos_lr: false          # cosine instead of linear decay
momentum: 0.937        # SGD momentum / AdamW beta1
weight_decay: 0.0005   # on conv/linear weights only, scaled by batch*accumulate/nbs
nbs: 64                # nominal batch size: gradients accumulate to it
warmup_epochs: 3.0     # warm-up length in epochs ...
warmup_min_iters: 0    # ... but at least this many iterations; never into the final epoch
warmup_momentum: 0.8   # momentum at the start of warm-up
warmup_bias_lr: 0.1    # bias learning rate at the start of warm-up
grad_clip: 10.0        # max gradient norm
ema_decay: 0.9999      # EMA decay ...
ema_tau: 2000          # ... ramped as decay * (1 - exp(-updates / tau))

# --- loss ---
box: 7.5               # CIoU box loss gain
cls: 0.5               # BCE classification loss gain
dfl: 1.5               # distribution focal loss gain
tal_topk: 10           # task-aligned assigner: candidates per object (one-to-one branch uses 1)
o2o_anneal: 0.0        # YOLOv10: the one-to-one top-k falls from tal_topk to 1 over this fraction of the epochs (0 = always 1; optimizer auto's short runs: 0.25)
o2o_cls_lr: 1.0        # YOLOv10: lr multiplier of the one-to-one class branch (optimizer auto's short runs: 5)
o2o_detach: true       # YOLOv10: the one-to-one branch sees detached neck maps, as the reference's (short runs: false)
tal_alpha: 0.5         # classification score exponent in the alignment metric
tal_beta: 6.0          # IoU exponent in the alignment metric

# --- distillation (gnv2.train.distill; only with a teacher) ---
teacher: null          # a gnv2 .pt (converted reference weights too) that teaches the classes it shares by name
distill_cls: 1.0       # gain of the classification distillation (binary KL on the shared classes' scores)
distill_dfl: 1.0       # gain of the localisation distillation (KL on the DFL bin distributions)
distill_feat: 0.0      # gain of the neck-map imitation through 1x1 identity-initialised adapters (0 = off)
temperature: 2.0       # softening of both head distributions (the DFL term is scaled by its square)

# --- validation ---
conf: 0.001            # score threshold for validation
iou: 0.7               # NMS IoU threshold
max_det: 300           # detections kept per image

# --- augmentation (train split only) ---
hsv_h: 0.015           # hue gain (fraction)
hsv_s: 0.7             # saturation gain (fraction)
hsv_v: 0.4             # value gain (fraction)
degrees: 0.0           # rotation (+/- deg)
translate: 0.1         # translation (+/- fraction)
scale: 0.5             # scale gain (+/-)
shear: 0.0             # shear (+/- deg)
perspective: 0.0       # perspective (+/- fraction)
flipud: 0.0            # vertical flip probability
fliplr: 0.5            # horizontal flip probability
mosaic: 1.0            # mosaic probability
mixup: 0.0             # mixup probability
close_mosaic: 10       # turn mosaic off for the last N epochs
