"""``pdckd-bench``: the measured bench (pdckd.bench.cli) and its two studies, one console script.

    pdckd-bench [bench options]                 latency, params/FLOPs, parity, CI gate (pdckd.bench.cli)
    pdckd-bench noise --repeat 5 [options]      run-to-run spread of the gate ratios (pdckd.bench.noise)
    pdckd-bench pareto [options]                student-size fronts: accuracy vs latency (pdckd.report.pareto)
    pdckd-bench faults --model DIR [options]    fault detection before/after the fault detector (pdckd.bench.faults)

The dispatch lives here, above both packages, so that the bench never imports the report layer
(pareto trains students and builds report tables) and bench.cli and bench.noise do not import
each other in a circle.
"""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "noise":
        from pdckd.bench.noise import main as noise_main

        return noise_main(argv[1:])
    if argv and argv[0] == "faults":
        from pdckd.bench.faults import main as faults_main

        return faults_main(argv[1:])
    if argv and argv[0] == "pareto":
        from pdckd.report.pareto import main as pareto_main

        return pareto_main(argv[1:])
    from pdckd.bench.cli import main as bench_main

    return bench_main(argv)


if __name__ == "__main__":
    sys.exit(main())
