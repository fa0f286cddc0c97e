"""Layer 6, control: the TransformerMPC execution loop.

* :mod:`~tmpc.control.types` — :class:`PipelineConfig`, :class:`Result`, :class:`Timing` and
  the records a step passes on (:class:`Prediction`, :class:`Answer`, :class:`Attempt`);
* :mod:`~tmpc.control.reduced` — the reduced QP: reduce, solve, verify, repair;
* :mod:`~tmpc.control.polishing` — exact vertices of non-active-set answers;
* :mod:`~tmpc.control.loop` — :class:`TransformerMPC`: predict → reduce → solve → verify →
  repair → full;
* :mod:`~tmpc.control.step` — :class:`StepController`: the lean certified step
  ``u0, candidate = step(θ)`` (previous set shifted → prediction → dual active-set method, one
  compiled call; DAQP only for numerical trouble);
* :mod:`~tmpc.control.daqp_hot` — :class:`HotDaqp`, the step's DAQP fallback;
* :mod:`~tmpc.control.plant_commands` — what a control loop calls on both controllers:
  ``command(θ)`` (the absolute input), ``controller(θ)`` (z*, for ``robot.simulate``), ``reset``.
"""
