"""Layer 4, data: datasets of certified MPC solutions with their active sets (``tmpc data``).

* :mod:`~tmpc.datasets.spec` — :class:`RobotSpec` and :class:`GenerationConfig`;
* :mod:`~tmpc.datasets.chunks` — the unit of work: sample, solve, certify one chunk;
* :mod:`~tmpc.datasets.executors` — run chunks here, on processes or on Dask;
* :mod:`~tmpc.datasets.generate` — the resumable driver;
* :mod:`~tmpc.datasets.chunkfile` — one chunk's files: atomic writes, checksum, verified reads;
* :mod:`~tmpc.datasets.store` — the dataset folder, :class:`Dataset` (verified) and its split;
* :mod:`~tmpc.datasets.card` — the dataset card.
"""
