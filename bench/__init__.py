"""pdckd.bench: latency / params / FLOPs / parity harness and the CI regression gate."""
