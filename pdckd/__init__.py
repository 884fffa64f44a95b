"""pdckd: physics-guided dual-consistency knowledge distillation for IMU joint-torque estimation.

This top-level module imports nothing heavy (no torch, no numpy), so ``import pdckd.runtime``
on a gateway without torch stays light. The torch core lives in submodules that are imported
explicitly (``pdckd.core.teacher``, ``pdckd.core.student``, ``pdckd.core.losses``, ``pdckd.core.train`` ...).
"""

__version__ = "0.1.0"
