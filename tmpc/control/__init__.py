"""Layer 6, control: the TransformerMPC execution loop.

* :mod:`~tmpc.control.types` — :class:`PipelineConfig`, :class:`Result`, :class:`Timing`;
* :mod:`~tmpc.control.loop` — :class:`TransformerMPC`: predict → reduce → solve → verify →
  repair → full.
"""
