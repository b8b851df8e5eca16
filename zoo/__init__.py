"""vbes-zoo: the trained policies of vbes's model zoo, ``push/<name>/`` with ``policy.zip``,
``config.json``, ``curve.csv``, ``summary.json`` and ``card.json`` each. Data only: vbes finds
this folder through :func:`vbes.behaviors.zoo.shipped_dir` and never writes into it (``vbes
library zoo add`` writes to the user's zoo)."""
