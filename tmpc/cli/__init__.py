"""Layer 9, the command line: ``tmpc data | train | bench … | figures | report | reproduce``.

* :mod:`~tmpc.cli.main` — the entry point and its subcommand registry;
* :mod:`~tmpc.cli.data` — ``tmpc data``;
* :mod:`~tmpc.cli.train` — ``tmpc train``;
* :mod:`~tmpc.cli.reproduce` — ``./reproduce.sh``: every stage, resumable.

The benchmarks (``tmpc bench …``) live in :mod:`tmpc.experiments`.
"""
