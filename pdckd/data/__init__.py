"""Gait data, numpy/scipy only: the embedded synthetic generator (synthetic, gait_patterns, dynamics,
wholebody, imu_sim, conditions; cached by cache, identified by fingerprint), real recordings read
through column maps (tables, colmap, mapped, camargo, maps/*.toml), the ``GaitCycles`` container
(dataset), the subject split (split) and the spec resolver (source). docs/design.md §3."""
