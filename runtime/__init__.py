"""pdckd.runtime: onnxruntime + numpy only. Never imports torch (tested in a subprocess)."""

from .calibration import Calibration, CalibrationError
from .errors import InvalidInputError, MissingExtraError, ModelLoadError, ModelOutputError, PdckdRuntimeError
from .estimator import TorqueEstimator
from .faults import POLICIES, CycleStatus, FaultDetector, SegmentSwapError
from .manifest import Manifest, read_manifest
from .multistream import MultiStreamEstimator
from .plausibility import FullScale, InputStats
from .segmentation import DetectorConfig, HeelStrikeDetector
from .session import SessionSettings
from .step import StepModel, StepStream
from .steps import StepsModel
from .streaming import (EVENT_KINDS, Cycle, PushResult, SampleEstimates, StreamConfig, StreamEvent,
                        StreamingEstimator)

__all__ = [
    "PdckdRuntimeError", "ModelLoadError", "InvalidInputError", "ModelOutputError", "MissingExtraError",
    "Calibration", "CalibrationError", "SegmentSwapError", "CycleStatus", "FaultDetector", "POLICIES",
    "TorqueEstimator", "StepModel", "StepStream", "StepsModel", "StreamingEstimator", "MultiStreamEstimator",
    "FullScale", "InputStats", "StreamConfig", "DetectorConfig", "HeelStrikeDetector",
    "Cycle", "StreamEvent", "EVENT_KINDS", "PushResult", "SampleEstimates", "SessionSettings", "Manifest", "read_manifest",
]
