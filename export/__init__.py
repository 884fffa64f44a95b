"""pdckd.export: student checkpoint -> folded, verified, quantised ONNX artifacts with a manifest."""
