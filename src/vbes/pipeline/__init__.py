"""The staged, resumable end-to-end pipeline (``vbes reproduce``, ``vbes demo``)."""
