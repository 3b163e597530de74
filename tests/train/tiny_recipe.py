"""Overrides for the loop-mechanics tests: 64 px, batch 4, a step per batch, no warm-up, no figures, and the
direct conv kernels (the default, named so that a change of default cannot change what these tests compare)."""

TINY = dict(imgsz=64, batch=4, nbs=4, workers=0, epochs=1, warmup_epochs=0, close_mosaic=0, plots=False,
            conv_kernel="direct")
