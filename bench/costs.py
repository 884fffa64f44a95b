"""Parameters, FLOPs and bytes on disk: teacher vs student.

Parameters and FLOPs are each counted two independent ways (docs/design.md §6, ``pdckd.core.flops.model_cost``):
``p.numel()`` vs layer hyper-parameters, and ``torch.utils.flop_counter`` on a real forward pass vs
a closed-form count from the layer sizes. FLOPs = 2 x multiply-accumulates of the matmuls/convs
(pdckd.core.flops' convention; ``macs`` is the paper's Table 2 unit). The teacher's CWT front-end runs
as a matmul and so is inside ``flops`` (``cwt_in_flops``); ``network_flops``/``network_macs``
leave it out, like the paper, which treats the CWT as preprocessing. Params must agree exactly and FLOPs to
``AGREE_RTOL``; where they do not, the table says so instead of picking one. One cycle: batch 1,
101 steps.

``params`` counts the model as trained (the student with its adapter W_S); ``params_deployed``
counts the numbers stored in the exported fp32 graph (adapter folded into the head), read from the
ONNX initializers: the size of what actually ships.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from pdckd.schema import SEQ_LEN

log = logging.getLogger(__name__)

#: both FLOP methods count exactly the same matmuls (pdckd.core.flops), so they must be equal; the tolerance
#: only absorbs float rounding of a count (none today): any real disagreement is far larger.
AGREE_RTOL = 1e-9


def onnx_param_count(path: Path) -> int:
    """Numbers stored as initializers in an ONNX graph (weights, biases, quantisation scales), the
    fault detector's fused constants (``fault.*``: selection matrices and indices, no learned number;
    pdckd.export.fault_graph) left out: the count is the model's."""
    import onnx
    from onnx import numpy_helper

    from pdckd.export.fault_graph import PREFIX

    m = onnx.load(str(path), load_external_data=True)
    return int(sum(numpy_helper.to_array(t).size for t in m.graph.initializer if not t.name.startswith(PREFIX)))


def file_bytes(path: Path) -> int:
    """Bytes on disk, counting an external-data sibling (``<file>.data``) where the export wrote one."""
    n = path.stat().st_size
    ext = path.with_name(path.name + ".data")
    return n + (ext.stat().st_size if ext.is_file() else 0)


def artifact_records(manifest: dict, model_dir: Path | None, extra: dict[str, Path | None]) -> dict[str, dict]:
    out: dict[str, dict] = {}
    if model_dir is not None:
        for variant, e in manifest.get("models", {}).items():
            p = Path(model_dir) / e["file"]
            got = file_bytes(p)
            out[f"student_{variant}"] = {"file": str(p), "bytes": got, "sha256": e.get("sha256"),
                                         "manifest_bytes": e.get("bytes"),
                                         "matches_manifest": e.get("bytes") in (None, got)}
    for name, p in extra.items():
        if p is not None and Path(p).is_file():
            out[name] = {"file": str(p), "bytes": file_bytes(Path(p))}
    return out


def _one(module, name: str, flops_mod) -> dict:
    c = flops_mod.model_cost(module, SEQ_LEN, name=name)
    rel = relative_diff(c.flops, c.flops_analytic)
    agree = c.params == c.params_analytic and rel <= AGREE_RTOL
    if not agree:
        log.warning("%s: counts disagree: params %d vs %d, FLOPs %d vs %d", name, c.params, c.params_analytic,
                    c.flops, c.flops_analytic)
    return {"status": "ok", "params": c.params, "params_analytic": c.params_analytic,
            "flops": {"flop_counter": c.flops, "analytic": c.flops_analytic, "rel_diff": rel, "agree": agree,
                      "macs": c.macs, "cwt_flops": c.cwt_flops, "cwt_in_flops": c.cwt_in_flops,
                      "network_flops": c.network_flops, "network_macs": c.network_macs, "breakdown": c.breakdown}}


def model_costs(student, teacher, fp32_onnx: Path | None) -> dict:
    """Costs of the student (and the teacher when given); modules are torch ``nn.Module``s or None."""
    try:
        from pdckd.core import flops as flops_mod
    except ImportError as e:
        return {"status": "unavailable", "reason": f"pdckd.core.flops not importable: {e}"}
    res: dict = {"status": "ok", "per": f"one cycle, batch 1, {SEQ_LEN} steps", "agree_rtol": AGREE_RTOL}
    for name, module in (("student", student), ("teacher", teacher)):
        if module is None:
            res[name] = {"status": "skipped", "reason": f"no {name} checkpoint"}
            continue
        try:
            res[name] = _one(module, name, flops_mod)
        except Exception as e:  # a counting failure is reported per model, not fatal to the run
            res[name] = {"status": "failed", "reason": f"{type(e).__name__}: {e}"}
    if fp32_onnx is not None and res["student"].get("status") == "ok":
        res["student"]["params_deployed"] = onnx_param_count(fp32_onnx)
    s, t = res["student"], res["teacher"]
    if s.get("status") == "ok" and t.get("status") == "ok":
        red = lambda a, b: float(100.0 * (1.0 - a / b))  # noqa: E731
        res["reduction_pct"] = {
            "params": red(s["params"], t["params"]),
            "flops": red(s["flops"]["flop_counter"], t["flops"]["flop_counter"]),
            "params_deployed": red(s["params_deployed"], t["params"]) if "params_deployed" in s else None,
        }
    else:
        res["reduction_pct"] = None
    if any(res[k].get("status") != "ok" for k in ("student", "teacher")):
        res["status"] = "partial"
    return res


def relative_diff(a: float, b: float) -> float:
    return float(abs(a - b) / max(abs(a), abs(b), np.finfo(float).tiny))


def stored_accuracy(student_ck: dict | None, teacher_ck: dict | None) -> dict:
    """Teacher vs student test accuracy as the student's training recorded them (same test split).

    ``pdckd.core.train.run`` evaluates the teacher it distilled from and the student on one test split
    and stores both in the student checkpoint's ``metrics``; the bench does not re-evaluate (it has
    no data). The record only counts for the benched teacher when that teacher is the student's:
    its ``teacher_key`` must equal the key of the student's training config and its data
    fingerprint the student's, else ``status`` is ``"mismatch"`` with the reason.
    """
    from pdckd.core.config import teacher_key_of

    if student_ck is None:
        return {"status": "skipped", "reason": "no student checkpoint"}
    m = student_ck.get("metrics") or {}
    test = m.get("test") or {}
    if not {"teacher", "student"} <= set(test):
        return {"status": "skipped", "reason": "the student checkpoint stores no teacher/student test metrics"}
    keep = ("r2", "rmse")
    rec = {"status": "ok", "source": "student checkpoint metrics.test (pdckd.core.train.run, test split)",
           "joints": list(test["student"]["joints"]), "data_fingerprint": m.get("data_fingerprint"),
           "student": {k: list(test["student"][k]) for k in keep}, "teacher": {k: list(test["teacher"][k]) for k in keep}}
    ext = m.get("external") or {}
    if {"teacher", "student"} <= set(ext):  # the external population (issue 20), beside the internal split
        ci = ext.get("r2_ci95") or {}
        rec["external"] = {"population": ext.get("population"),
                           **{who: {**{k: list(ext[who][k]) for k in keep},
                                    "r2_ci95": [ci[who]["lo"], ci[who]["hi"]] if who in ci else None}
                              for who in ("student", "teacher")}}
    if teacher_ck is None:
        return {**rec, "status": "mismatch", "reason": "no teacher checkpoint to tie the record to"}
    try:
        want = teacher_key_of(m["config"]) if m.get("config") else None
    except KeyError as e:  # a config of another version (no such key or teacher preset): cannot tie
        return {**rec, "status": "mismatch", "reason": f"the student's stored config cannot name its teacher: missing {e}"}
    rec["teacher_key"] = teacher_ck.get("teacher_key")
    if want != teacher_ck.get("teacher_key") or teacher_ck.get("data") != m.get("data_fingerprint"):
        return {**rec, "status": "mismatch",
                "reason": f"benched teacher has key {teacher_ck.get('teacher_key')} on data {teacher_ck.get('data')}; "
                          f"the student was distilled from key {want} on {m.get('data_fingerprint')}"}
    return rec
