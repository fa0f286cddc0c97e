"""Layer 8, outputs: what a reader sees, drawn from the result CSVs alone.

* :mod:`~tmpc.outputs.schemas` — the CSVs, run files and dataset cards figures, report and
  notebooks read;
* :mod:`~tmpc.outputs.figures` — ``tmpc figures``;
* :mod:`~tmpc.outputs.report` — ``tmpc report`` (``paper/report.md`` and the README headline);
* :mod:`~tmpc.outputs.notebooks` — ``tmpc notebooks``: the notebooks' shared set-up and their
  execution.
"""
