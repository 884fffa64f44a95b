"""pdckd.runtime: onnxruntime + numpy only. Never imports torch (tested in a subprocess)."""

from .calibration import Calibration, CalibrationError
from .errors import InvalidInputError, ModelLoadError, ModelOutputError, PdckdRuntimeError
from .estimator import TorqueEstimator
from .manifest import Manifest, read_manifest
from .segmentation import DetectorConfig, HeelStrikeDetector
from .session import SessionSettings
from .step import StepModel, StepStream
from .streaming import (EVENT_KINDS, Cycle, PushResult, SampleEstimates, StreamConfig, StreamEvent,
                        StreamingEstimator)

__all__ = [
    "PdckdRuntimeError", "ModelLoadError", "Calibration", "CalibrationError", "InvalidInputError", "ModelOutputError",
    "TorqueEstimator", "StepModel", "StepStream", "StreamingEstimator", "StreamConfig", "DetectorConfig", "HeelStrikeDetector",
    "Cycle", "StreamEvent", "EVENT_KINDS", "PushResult", "SampleEstimates", "SessionSettings", "Manifest", "read_manifest",
]
