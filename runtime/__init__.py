"""pdckd.runtime: onnxruntime + numpy only. Never imports torch (tested in a subprocess)."""
