"""Where the physics residual holds: swing detected from the IMU, and the gated L_phy.

The rigid-body operator of L_phy (pdckd.core.physics, paper eq. 8–9) has no ground-reaction force:
over the whole cycle it explains 15–35 % of the torque variance, but in swing, where shank and foot
are nearly free bodies, 93 % (knee) and 74 % (ankle) (docs/results/2026-12-17_kd_diagnosis.md §1).
The gated form applies the residual only where that holds:

    L_phy,gated = Σ_i Σ_t w(i,t) ‖τ_S(i,t) − τ_dyn(i,t)‖²₂ / max(1, Σ_i Σ_t w(i,t))

w(i,t) = 1 in the detected swing of cycle i, else 0. The normalisation by the gated sample count
(not B·T) keeps γ's meaning per sample, as in eq. 9; ``gate="none"`` is eq. 9 itself (the paper's
ungated form, kept for the ablation).

Swing detection (inputs only, no labels): a cycle runs heel strike to heel strike. Push-off ends
in the foot's fastest toes-down rotation, the negative peak of the foot gyroscope's sagittal (z)
rate (the IMU gait-event rule of Aminian et al. 2002 for the shank, applied to the foot); the foot
leaves the ground just after it. Toe-off is the argmin of the foot z rate over
``SEARCH = (40 %, 85 %)`` of the cycle; swing starts ``MARGIN`` samples later and runs to the cycle's
end (the next heel strike). On the embedded synthetic data the rule puts ≥ 97 % of the gated samples
where the true vertical ground force is below 5 % of body weight (tests/core/test_physics_gate.py).

Sensor sets (:mod:`pdckd.sensors`): the rule reads the foot IMU only, so it works on any set that
has the foot (its ``foot_gyro_z`` is found in the set's channel list). Without a foot IMU there is
no swing detection: ``pdckd.core.train`` refuses ``physics_gate="swing"`` before training (a
:class:`TrainingError` naming the sensors), and the metrics' swing PCE is None for such a run.
"""

from __future__ import annotations

import numpy as np
import torch

from pdckd.errors import DataError
from pdckd.schema import CHANNELS

__all__ = ["GATES", "SEARCH", "MARGIN", "GATE_CHANNEL", "has_gate_channel", "toe_off_index", "swing_mask",
           "gated_physics_loss", "physics_term"]

#: physics gates of the recipe (TrainConfig.physics_gate): "none" = paper eq. 9, "swing" = gated
GATES = ("none", "swing")
SEARCH = (0.40, 0.85)  # fraction of the cycle in which toe-off (the foot's push-off peak) is searched
MARGIN = 3  # samples (3 % of a cycle) from the push-off peak to the first gated sample
#: the channel swing detection reads (the foot IMU's sagittal rate)
GATE_CHANNEL = "foot_gyro_z"
_FOOT_GZ = CHANNELS.index(GATE_CHANNEL)  # its column in the 24-channel set


def has_gate_channel(channels=CHANNELS) -> bool:
    """True when a sensor set's ``channels`` include the foot gyroscope the swing gate reads."""
    return GATE_CHANNEL in tuple(channels)


def toe_off_index(x: torch.Tensor, channels=CHANNELS) -> torch.Tensor:
    """(B,) long: sample of the foot gyroscope's most negative z rate within SEARCH.

    ``x`` (B, T, C) raw, its columns ``channels`` (default the 24).

    Raises:
        DataError: ``x`` is not (B, T, len(channels)), or the channels have no foot IMU.
    """
    channels = tuple(channels)
    if x.ndim != 3 or x.shape[-1] != len(channels):
        raise DataError(f"swing detection needs raw IMU cycles (B, T, {len(channels)}), got {tuple(x.shape)}")
    if not has_gate_channel(channels):
        from pdckd.sensors import segments_of

        raise DataError(f"swing detection reads the foot gyroscope ({GATE_CHANNEL}); sensors "
                        f"{list(segments_of(channels))} have no foot IMU")
    T = x.shape[1]
    lo, hi = int(round(SEARCH[0] * (T - 1))), int(round(SEARCH[1] * (T - 1))) + 1
    return lo + torch.argmin(x[:, lo:hi, channels.index(GATE_CHANNEL)], dim=1)


def swing_mask(x: torch.Tensor, channels=CHANNELS) -> torch.Tensor:
    """(B, T) float mask, 1 from toe-off + MARGIN to the end of the cycle, in ``x``'s dtype/device."""
    start = toe_off_index(x, channels) + MARGIN  # (B,)
    t = torch.arange(x.shape[1], device=x.device)
    return (t[None, :] >= start[:, None]).to(x.dtype if x.is_floating_point() else torch.float32)


def swing_mask_np(x: np.ndarray, channels=CHANNELS) -> np.ndarray:
    """numpy twin of :func:`swing_mask` for the metrics: (N, T) bool."""
    return swing_mask(torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32)), channels).numpy() > 0.5


def gated_physics_loss(tau_s: torch.Tensor, tau_dyn: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """Module docstring's L_phy,gated; ``tau_*`` (B, T, J), ``w`` (B, T) in {0, 1}. Neither side detached."""
    if tau_s.shape != tau_dyn.shape or tau_s.ndim != 3 or w.shape != tau_s.shape[:2]:
        raise DataError(f"gated_physics_loss: need (B, T, J) torques and a (B, T) gate, got {tuple(tau_s.shape)}, "
                        f"{tuple(tau_dyn.shape)}, {tuple(w.shape)}")
    from .device import full_precision

    with full_precision(tau_s.device):  # float32 at least, even under autocast, as eq. 9 (pdckd.core.physics)
        dt = torch.promote_types(tau_s.dtype, torch.float32)
        w = w.to(dt)
        sq = (tau_s.to(dt) - tau_dyn.to(dt)).pow(2).sum(-1)  # (B, T)
        return (w * sq).sum() / w.sum().clamp_min(1.0)


def physics_term(gate: str, tau_s: torch.Tensor, tau_dyn: torch.Tensor, x: torch.Tensor,
                 channels=CHANNELS) -> torch.Tensor:
    """L_phy of the recipe: eq. 9 for ``gate="none"``, the swing-gated form for ``"swing"``.

    ``x`` (B, T, C): the raw inputs of the batch (as augmented), where swing is detected; ``channels``
    its columns (the swing gate needs the foot IMU: :func:`toe_off_index` raises DataError without it)."""
    from .physics import physics_loss

    if gate == "none":
        return physics_loss(tau_s, tau_dyn)
    if gate == "swing":
        return gated_physics_loss(tau_s, tau_dyn, swing_mask(x, channels))
    raise ValueError(f"unknown physics gate {gate!r}; expected one of {GATES}")
