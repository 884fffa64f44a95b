"""pdckd.bench: latency / params / FLOPs / parity harness and the CI regression gate.

Command line: ``pdckd-bench`` (cli.py), ``pdckd-bench noise`` (noise.py), ``pdckd-bench pareto``
(pareto.py). Library: ``harness.run`` (one measured run -> result document), ``schema.validate``
(the document's schema, ``pdckd-bench`` v1), ``gate.check`` (in-run ratios vs a baseline),
``timing`` (interleaved timer, statistics), ``backends`` (one adapter per engine), ``costs``
(params/FLOPs/bytes), ``machine`` (the machine record). Nothing heavy is imported here.
"""
