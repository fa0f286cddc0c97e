"""Benchmarks behind ``tmpc bench ...``: each module exposes ``add_arguments`` and ``run``."""
