"""The torch core: models, losses, physics and training. Imported explicitly, module by module.

    cwt.py, teacher.py          the CWT+CNN+attention teacher (its presets: TEACHER_PRESETS)
    student.py, normalization.py the GRU student and the per-channel input normaliser it carries
    losses.py, fisher.py        PDC-KD's loss terms; Fisher-weighted Gram alignment
    physics.py                  the Newton–Euler residual with a Cholesky-parameterised inertia
    metrics.py                  R², RMSE, NRMSE, PCC, PCE, peak error (one definition each)
    config.py                   the frozen TrainConfig saved into every checkpoint; its run keys
    checkpoint.py               the teacher and student checkpoint formats (one owner, both)
    train.py                    the resumable two-stage loop: teacher (trained or reused), student
    augment.py                  IMU augmentation of the training batches
    device.py, distributed.py   device/dtype policy; data-parallel training under torchrun
    flops.py                    parameters and FLOPs, counted two ways

Layer rule (tests/test_layers.py): the core imports only the base modules (pdckd.errors, pdckd.io,
pdckd.schema, pdckd.paths), pdckd.data and the torch-free pdckd.runtime; never export, bench,
report or a CLI. The data and the flow through these modules: docs/design.md §2.
"""
