"""Benchmarks behind ``tmpc bench ...``: each module has one frozen ``*Settings`` dataclass
and ``run(settings)`` (the command line is generated from it, :mod:`tmpc.cli.commands`).

* :mod:`~tmpc.experiments.conformance` — ``tmpc bench solvers``;
* :mod:`~tmpc.experiments.inference` — ``tmpc bench inference``;
* :mod:`~tmpc.experiments.sweep` — ``tmpc bench sweep``: settings and instances in
  :mod:`~tmpc.experiments.sweep_setup`, the timed methods in
  :mod:`~tmpc.experiments.sweep_timing`, the summary in :mod:`~tmpc.experiments.speedups`;
* :mod:`~tmpc.experiments.closed_loop` — ``tmpc bench closedloop``;
* :mod:`~tmpc.experiments.nmpc` — ``tmpc bench nmpc``;
* :mod:`~tmpc.experiments.bench_settings` and :mod:`~tmpc.experiments.clock` — shared
  settings and timing discipline.
"""
