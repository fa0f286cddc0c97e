"""Training of every model of one robot's dataset (``tmpc train``).

* :mod:`~tmpc.learn.training.settings` — :class:`ModelsConfig` and the per-robot defaults;
* :mod:`~tmpc.learn.training.training_data` — the split dataset and its scoring;
* :mod:`~tmpc.learn.training.fitting` — the PyTorch loop (AdamW, cosine decay, early stop);
* :mod:`~tmpc.learn.training.neural` — Π^c and Π^w trained, evaluated and exported;
* :mod:`~tmpc.learn.training.suite` — any model by name, saved with its ``model.json``.
"""
