"""Layer 2, the controller's problem: linear MPC written as a parametric QP.

* :mod:`~tmpc.mpc.linear_mpc` — :class:`LinearMPC`, its condensed and sparse QPs;
* :mod:`~tmpc.mpc.stages` — the inequality rows of one stage, before condensing;
* :mod:`~tmpc.mpc.lqr` — the discrete LQR gain and terminal cost.
"""
