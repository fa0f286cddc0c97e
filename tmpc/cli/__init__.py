"""Layer 9, the command line: ``tmpc data | train | bench … | figures | report | reproduce``.

* :mod:`~tmpc.cli.commands` — every entry point: its settings dataclass and run function;
* :mod:`~tmpc.cli.main` — the ``tmpc`` command, options generated from those dataclasses;
* :mod:`~tmpc.cli.data` — ``tmpc data``;
* :mod:`~tmpc.cli.train` — ``tmpc train``;
* :mod:`~tmpc.cli.publish` — the settings of ``tmpc figures`` and ``tmpc report``;
* :mod:`~tmpc.cli.reproduce` — ``./reproduce.sh``: every stage, resumable.

The benchmarks (``tmpc bench …``) live in :mod:`tmpc.experiments`.
"""
