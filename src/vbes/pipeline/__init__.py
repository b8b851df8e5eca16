"""The staged, resumable end-to-end pipeline (``vbes reproduce``, ``vbes demo``): the driver
:mod:`~vbes.pipeline.reproduce`, a module per stage, the stage machinery
:mod:`~vbes.pipeline.stage` and what each scale runs, :mod:`~vbes.pipeline.scales`."""
