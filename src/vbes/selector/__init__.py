"""The visually-grounded behavior selector (paper section 3.1, eq. 1-4).

* :mod:`~vbes.selector.config`: typed configs and the presets tiny / small / paper.
* :mod:`~vbes.selector.model`: GRNN features -> object crop -> one key per behavior, with the
  occupancy, view-prediction and detector heads; the losses of eq. 2-4.
* :mod:`~vbes.selector.batches`: scene items (the ``vbes.data.SceneDataset`` contract) to batches,
  input checks; :mod:`~vbes.selector.simdata`: scenes straight from the simulator.
* :mod:`~vbes.selector.train`, :mod:`~vbes.selector.validate`: resumable training, validation
  on held-out objects; :mod:`~vbes.selector.checkpoint`: checkpoints tied to a library.
* :mod:`~vbes.selector.inference`: :class:`Selector` (views -> box and ranked behaviors).
* :mod:`~vbes.selector.pictures`, :mod:`~vbes.commands.selector`: pictures and commands.
"""
