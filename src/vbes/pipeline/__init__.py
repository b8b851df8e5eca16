"""The staged, resumable end-to-end pipeline (``vbes reproduce``, ``vbes demo``).

:mod:`~vbes.pipeline.reproduce` drives the stages in order, one module each (objects and
library in :mod:`~vbes.pipeline.objects`, then collection, selector, baselines, imitation,
evaluation, report); :mod:`~vbes.pipeline.stage` records and skips them and
:mod:`~vbes.pipeline.scales` holds what each scale runs.
"""
