"""Names, units and conventions shared by every part of pdckd. Pure Python: no numpy, no torch.

Sign convention (written once, used everywhere): joint moments are *internal* sagittal moments,
normalised by body mass, in N·m/kg, with extensor / plantarflexor moments positive:
hip extension +, knee extension +, ankle plantarflexion +. Joint angles follow the clinical
convention: hip flexion +, knee flexion +, ankle dorsiflexion +.
"""

SEGMENTS = ("pelvis", "thigh", "shank", "foot")
SENSOR_KINDS = ("acc", "gyro")
AXES = ("x", "y", "z")

#: the 24 input channels, in model order: {segment}_{acc|gyro}_{x|y|z}
CHANNELS = tuple(f"{seg}_{kind}_{ax}" for seg in SEGMENTS for kind in SENSOR_KINDS for ax in AXES)
CHANNEL_UNITS = tuple("m/s^2" if "_acc_" in c else "rad/s" for c in CHANNELS)

JOINTS = ("hip", "knee", "ankle")
TORQUE_UNITS = "N*m/kg"
#: the distal segment whose IMU observes each joint's rotation (physics loss, paper §3.4)
JOINT_DISTAL_SEGMENT = {"hip": "thigh", "knee": "shank", "ankle": "foot"}

ACTIVITIES = ("level_walk", "ramp_ascent", "ramp_descent", "stair_ascent", "stair_descent", "treadmill")

SEQ_LEN = 101  #: one gait cycle, heel strike to heel strike, resampled to 101 points (0..100 %)
SAMPLE_RATE_HZ = 200.0  #: IMU stream rate
GRAVITY = 9.80665  #: m/s^2

#: Each IMU's z axis is, before the random sensor-to-segment misalignment, the segment's
#: medio-lateral axis (pointing to the subject's right), so sagittal rotation is mostly about z.
SAGITTAL_AXIS = 2

N_CHANNELS = len(CHANNELS)
N_JOINTS = len(JOINTS)


def channel_index(name: str) -> int:
    """Index of a channel name; raises KeyError naming the unknown channel and the valid ones."""
    try:
        return CHANNELS.index(name)
    except ValueError:
        raise KeyError(f"unknown channel {name!r}; expected one of {', '.join(CHANNELS)}") from None


def gyro_slice(segment: str) -> slice:
    """Channel slice of a segment's gyroscope (x, y, z)."""
    i = channel_index(f"{segment}_gyro_x")
    return slice(i, i + 3)


def acc_slice(segment: str) -> slice:
    """Channel slice of a segment's accelerometer (x, y, z)."""
    i = channel_index(f"{segment}_acc_x")
    return slice(i, i + 3)
