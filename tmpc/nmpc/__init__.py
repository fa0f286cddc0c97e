"""Nonlinear MPC among many obstacles: learned constraint removal and log-sum-exp merging."""
