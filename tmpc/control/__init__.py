"""Layer 6, control: the TransformerMPC execution loop.

* :mod:`~tmpc.control.types` — :class:`PipelineConfig`, :class:`Result`, :class:`Timing` and
  the records a step passes on (:class:`Prediction`, :class:`Answer`, :class:`Attempt`);
* :mod:`~tmpc.control.reduced` — the reduced QP: reduce, solve, verify, repair;
* :mod:`~tmpc.control.polishing` — exact vertices of non-active-set answers;
* :mod:`~tmpc.control.loop` — :class:`TransformerMPC`: predict → reduce → solve → verify →
  repair → full.
"""
