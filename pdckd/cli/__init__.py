"""The console scripts of the core and the whole chain: ``pdckd-data`` (data.py), ``pdckd-train``
(train.py), ``pdckd-run`` (run.py) and the ``pdckd-bench`` dispatcher (bench.py).

The top layer: a CLI may import any part of pdckd; nothing in pdckd imports a CLI. Each module's
``main(argv) -> int`` parses, calls the library, prints the result and maps the package's errors
(pdckd.errors.PdckdError) to exit status 2. ``pdckd-export`` and ``pdckd-report`` live with their
applications (pdckd.export.cli, pdckd.report.cli).
"""
