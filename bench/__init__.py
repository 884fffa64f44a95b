"""pdckd.bench: latency / params / FLOPs / parity harness and the CI regression gate.

Command line: ``pdckd-bench`` (cli.py) and ``pdckd-bench noise`` (noise.py), dispatched by
pdckd.cli.bench (which also routes ``pdckd-bench pareto`` to pdckd.report.pareto, a layer above).
Library: ``harness.run`` (one measured run -> result document), ``schema.validate`` (the
document's schema, ``pdckd-bench`` v1), ``gate.check`` (in-run ratios vs a baseline),
``backends`` (one adapter per engine; sessions from pdckd.runtime.session), ``costs``
(params/FLOPs/bytes), ``machine`` (the machine record), ``errors`` (BenchError and its kinds,
under pdckd.errors.PdckdError). The timer is pdckd.timing. Nothing heavy is imported here.
"""
