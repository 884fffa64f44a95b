"""pdckd-report and the studies built on the whole chain (trains, exports, benches, tabulates).

    protocol.py     what is run: the run specs per preset and seed, their directories, done-checks
    jobs.py         running them: one child process per job, resumable, with memory and time records
    paper.py        the paper's published values, quoted for comparison
    stats.py        seed statistics: means, t intervals, paired differences, verdicts
    format.py       cell formatting of the markdown tables (values, mean ± sd, paired differences)
    tables.py       the report's tables and claims, built from collected runs
    figures.py      the report's figures (PNG)
    document.py     report.md: the tables, figures and claims in reading order
    cli.py          ``pdckd-report``: plan, run, collect, write report.md / report.json
    pareto.py       ``pdckd-bench pareto``: student-size fronts, accuracy vs latency
    calibration_eval.py  sensor-to-segment calibration measured on re-mounted synthetic streams

The top application layer: it may import anything below (core, data, export, bench, runtime);
nothing below imports it (tests/test_layers.py).
"""
