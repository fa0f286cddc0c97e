"""Layer 1, the problem: quadratic programs and everything that solves one on a given active set.

* :mod:`~tmpc.qp.program` — :class:`QP` (``min ½zᵀPz + qᵀz`` s.t. ``Gz <= h``, ``Az = b``);
* :mod:`~tmpc.qp.parametric` — :class:`ParametricQP` (``q``, ``h``, ``b`` affine in θ);
* :mod:`~tmpc.qp.rows` — row metadata (two-sided pairs, stages, quantities);
* :mod:`~tmpc.qp.solution` — :class:`Solution` and :class:`WarmStart`, what layers exchange;
* :mod:`~tmpc.qp.certificate` — the KKT certificate and its tolerance profiles;
* :mod:`~tmpc.qp.kkt` — the analytic solution on an active set (the paper's Lemma 2);
* :mod:`~tmpc.qp.polish` — exact vertices from interior-point answers;
* :mod:`~tmpc.qp.analytic` — the analytic path on the range-space kernel (any working set);
* :mod:`~tmpc.qp.range_space` — the exact optimum on any working set, certified and repaired
  (compiled; data in :mod:`~tmpc.qp.range_space_data`, NumPy reference in
  :mod:`~tmpc.qp.range_space_ref`);
* :mod:`~tmpc.qp.twosided` — one-sided rows merged back into two-sided form;
* :mod:`~tmpc.qp.kernels` — the compiled hot-path kernels (``kernels_ext.cpp``);
* :mod:`~tmpc.qp.qpbenchmark` — qpbenchmark's 62 MPC problems from the reference data.

Nothing here imports a solver backend, a dataset or a model.
"""
