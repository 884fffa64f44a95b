"""The paper's published values, quoted beside ours in every table of ``pdckd-report``.

Quoted from its tables and text, keyed by our activity, group and joint names. They were measured on
other data (Camargo et al. 2021), so the report compares patterns, not digits (``DIFFERENT_DATA``).
Data only: nothing here computes.
"""

from __future__ import annotations

#: our activity names -> the paper's task labels (Table 1 "Walk", Table A1 RA/RD/SA/SD/TM)
ACTIVITY_LABEL = {"level_walk": "Walk", "ramp_ascent": "RA", "ramp_descent": "RD", "stair_ascent": "SA",
                  "stair_descent": "SD", "treadmill": "TM"}

#: Table 1 (Walk) and Table A1 (others): per joint r2 (T, S), rmse (T, S), nrmse (T, S), pcc_s
TABLE1 = {
    "level_walk": {"hip": dict(r2=(0.971, 0.949), rmse=(0.0629, 0.0774), nrmse=(2.30, 3.04), pcc_s=None),
                   "knee": dict(r2=(0.795, 0.776), rmse=(0.1328, 0.1356), nrmse=(4.20, 4.39), pcc_s=None),
                   "ankle": dict(r2=(0.900, 0.891), rmse=(0.1549, 0.1666), nrmse=(4.94, 5.17), pcc_s=None)},
    "ramp_ascent": {"hip": dict(r2=(0.918, 0.873), rmse=(0.143, 0.177), nrmse=(5.58, 6.93), pcc_s=0.936),
                    "knee": dict(r2=(0.928, 0.831), rmse=(0.109, 0.165), nrmse=(4.19, 6.34), pcc_s=0.918),
                    "ankle": dict(r2=(0.950, 0.933), rmse=(0.162, 0.188), nrmse=(5.85, 6.80), pcc_s=0.966)},
    "ramp_descent": {"hip": dict(r2=(0.951, 0.934), rmse=(0.094, 0.109), nrmse=(3.48, 4.02), pcc_s=0.967),
                     "knee": dict(r2=(0.951, 0.947), rmse=(0.147, 0.153), nrmse=(5.11, 5.31), pcc_s=0.973),
                     "ankle": dict(r2=(0.943, 0.945), rmse=(0.126, 0.123), nrmse=(3.75, 3.66), pcc_s=0.973)},
    "stair_ascent": {"hip": dict(r2=(0.969, 0.952), rmse=(0.089, 0.110), nrmse=(3.28, 4.06), pcc_s=0.976),
                     "knee": dict(r2=(0.962, 0.958), rmse=(0.094, 0.098), nrmse=(3.31, 3.46), pcc_s=0.980),
                     "ankle": dict(r2=(0.973, 0.973), rmse=(0.154, 0.154), nrmse=(4.04, 4.04), pcc_s=0.986)},
    "stair_descent": {"hip": dict(r2=(0.921, 0.894), rmse=(0.096, 0.110), nrmse=(3.52, 4.06), pcc_s=0.946),
                      "knee": dict(r2=(0.967, 0.962), rmse=(0.135, 0.145), nrmse=(4.15, 4.44), pcc_s=0.981),
                      "ankle": dict(r2=(0.948, 0.952), rmse=(0.177, 0.171), nrmse=(5.37, 5.19), pcc_s=0.976)},
    "treadmill": {"hip": dict(r2=(0.985, 0.986), rmse=(0.039, 0.038), nrmse=(1.45, 1.41), pcc_s=0.993),
                  "knee": dict(r2=(0.977, 0.981), rmse=(0.055, 0.049), nrmse=(1.92, 1.72), pcc_s=0.991),
                  "ankle": dict(r2=(0.983, 0.976), rmse=(0.109, 0.127), nrmse=(3.21, 3.74), pcc_s=0.988)},
}

#: Table 2
TABLE2 = {"teacher": dict(params_m=32.24, flops_m=3257.21, latency_ms=1.97, fps=506),
          "student": dict(params_m=0.45, flops_m=45.27, latency_ms=1.02, fps=980)}

#: Table 3 (level walk): group -> joint -> metric -> (mean, sd)
TABLE3 = {
    "M0": {"hip": dict(r2=(0.9588, 0.0014), rmse=(0.069, 0.001), nrmse=(2.73, 0.05), pce=(0.279, 0.001)),
           "knee": dict(r2=(0.7659, 0.0114), rmse=(0.140, 0.003), nrmse=(4.49, 0.11), pce=(0.222, 0.002)),
           "ankle": dict(r2=(0.8830, 0.0070), rmse=(0.173, 0.005), nrmse=(5.34, 0.16), pce=(0.399, 0.003))},
    "M1": {"hip": dict(r2=(0.9582, 0.0019), rmse=(0.069, 0.002), nrmse=(2.75, 0.06), pce=(0.269, 0.001)),
           "knee": dict(r2=(0.7698, 0.0034), rmse=(0.139, 0.001), nrmse=(4.45, 0.03), pce=(0.223, 0.001)),
           "ankle": dict(r2=(0.8823, 0.0030), rmse=(0.173, 0.002), nrmse=(5.36, 0.07), pce=(0.395, 0.002))},
    "M2": {"hip": dict(r2=(0.9583, 0.0022), rmse=(0.069, 0.002), nrmse=(2.75, 0.07), pce=(0.269, 0.001)),
           "knee": dict(r2=(0.7685, 0.0033), rmse=(0.139, 0.001), nrmse=(4.46, 0.03), pce=(0.223, 0.002)),
           "ankle": dict(r2=(0.8855, 0.0012), rmse=(0.171, 0.001), nrmse=(5.29, 0.03), pce=(0.396, 0.002))},
    "M3": {"hip": dict(r2=(0.9588, 0.0013), rmse=(0.069, 0.001), nrmse=(2.73, 0.04), pce=(0.256, 0.001)),
           "knee": dict(r2=(0.7784, 0.0033), rmse=(0.136, 0.001), nrmse=(4.37, 0.03), pce=(0.406, 0.003)),
           "ankle": dict(r2=(0.8857, 0.0042), rmse=(0.171, 0.003), nrmse=(5.28, 0.10), pce=(0.625, 0.003))},
}

#: Table 4 (level walk): "Stability (CV)" matches the CV of PCE implied by its own ± values
TABLE4 = {
    "naive": {"hip": dict(pce=(0.269, 0.001), peak=0.171, cv_pct=0.25),
              "knee": dict(pce=(0.223, 0.002), peak=0.208, cv_pct=0.75),
              "ankle": dict(pce=(0.396, 0.002), peak=0.235, cv_pct=0.39)},
    "robust": {"hip": dict(pce=(0.256, 0.001), peak=0.169, cv_pct=0.40),
               "knee": dict(pce=(0.406, 0.003), peak=0.203, cv_pct=0.84),
               "ankle": dict(pce=(0.625, 0.003), peak=0.230, cv_pct=0.51)},
}

#: Table 6 (level walk, hip joint only)
TABLE6_HIP = {"teacher": dict(r2=0.971, rmse=0.0629, pce=None, peak=None),
              "M0": dict(r2=(0.9589, 0.0020), rmse=0.0688, pce=(0.279, 0.001), peak=0.4569),
              "larger": dict(r2=(0.9548, 0.0029), rmse=0.0721, pce=(0.285, 0.003), peak=0.4418),
              "fitnets": dict(r2=(0.9536, 0.0018), rmse=0.0731, pce=(0.269, 0.001), peak=0.4377),
              "M3": dict(r2=(0.9590, 0.0013), rmse=0.0688, pce=(0.256, 0.001), peak=0.169)}

#: Table A3 (stair ascent; the paper trains one model per joint, hence "per joint")
TABLEA3 = {"fisher_s_per_joint": (0.47, 0.02), "svd_s_per_joint": (0.05, 0.05),
           "student_train_s_per_joint_200_epochs": (166.1, 1.6), "total_offline_min_10runs_3joints": 83,
           "peak_gpu_mem_mb": 767.5, "peak_gpu_mem_mb_max": 891, "latency_ms": 1.02}

#: Table A4 (ramp ascent): sigma -> joint -> (rmse, pce)
TABLEA4 = {0.0: {"hip": (0.163, 1.026), "knee": (0.101, 5.822), "ankle": (0.127, 7.912)},
           0.1: {"hip": (0.165, 1.026), "knee": (0.104, 5.822), "ankle": (0.127, 7.912)},
           0.2: {"hip": (0.169, 1.025), "knee": (0.108, 5.823), "ankle": (0.128, 7.912)},
           0.5: {"hip": (0.179, 1.020), "knee": (0.132, 5.821), "ankle": (0.163, 7.912)},
           1.0: {"hip": (0.255, 0.991), "knee": (0.181, 5.818), "ankle": (0.201, 7.911)}}

#: §4.2.3: final PCE of Fig. 7 (ramp ascent); §4.2.4: CV of RMSE over 10 runs of Fig. 10 (walk), %
FIG7_FINAL_PCE = {"hip": 0.259, "knee": 0.403, "ankle": 0.633}
FIG10_RMSE_CV_PCT = {"hip": 4.7, "knee": 2.0, "ankle": 2.1}


def mean_of(v):
    """The mean of a quoted value, whether given as (mean, sd) or bare."""
    return v[0] if isinstance(v, tuple) else v


DIFFERENT_DATA = ("**different data: compare patterns, not digits** — the paper used Camargo et al. 2021 "
                  "(real subjects, level walk unless stated); we use the report's data set")
